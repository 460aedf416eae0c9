//! `runtime status`: live rates, tick times, misses, drops, swaps and errors of running
//! topologies, on this host (iceoryx2) and on the other hosts of a topology (zenoh).

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::Context as _;
use runtime_core::exec::hosts;
use runtime_core::status::discover::{self, Found};
use runtime_core::topology::Topology;
use zenoh::Wait as _;

use crate::hosts::PlaceArgs;

/// What `runtime status` is asked.
#[derive(clap::Args)]
pub struct StatusArgs {
    /// A topology file: show only its run and, when its nodes span hosts, ask the nodes on the
    /// other hosts too (over zenoh, with this host's certificate).
    pub file: Option<PathBuf>,
    /// The run's name, if it was started with `up --name`.
    #[arg(long)]
    pub name: Option<String>,
    #[command(flatten)]
    pub place: PlaceArgs,
    /// Print one JSON object per node instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Refresh every second until Ctrl-C.
    #[arg(long)]
    pub watch: bool,
    /// How long to wait for the running processes to answer, seconds.
    #[arg(long, default_value_t = 2.0, value_parser = crate::positive_seconds, allow_negative_numbers = true)]
    pub wait: f64,
}

/// Shows the status once, or until interrupted with `--watch`.
pub fn run(
    args: &StatusArgs,
    topology: Option<&Topology>,
    interrupt: &Arc<AtomicBool>,
) -> anyhow::Result<ExitCode> {
    let wait = Duration::from_secs_f64(args.wait);
    let remote = match topology {
        Some(t) => remote_session(t, &args.place)?,
        None => None,
    };
    let name = topology.map(|t| t.name.as_str());
    loop {
        let mut found = discover::local(name, wait).map_err(anyhow::Error::msg)?;
        if let (Some(r), Some(t)) = (&remote, topology) {
            // This host's nodes from shared memory, the other hosts' over the network (two
            // "hosts" on one machine, network namespaces, share /dev/shm).
            found.nodes.retain(|n| n.host == r.here);
            found.merge(discover::remote(&r.session, &t.name, wait));
        }
        if args.json {
            for n in &found.nodes {
                println!("{}", serde_json::to_string(n)?);
            }
        } else {
            if args.watch {
                // Clear the terminal and go home, as `watch` does.
                print!("\x1b[2J\x1b[H");
            }
            print!(
                "{}",
                render(&found, topology, remote.as_ref().map(|r| &r.others))
            );
        }
        if !args.watch || interrupt.load(Ordering::Relaxed) {
            return Ok(if found.nodes.is_empty() {
                ExitCode::FAILURE
            } else {
                ExitCode::SUCCESS
            });
        }
        std::thread::sleep(Duration::from_secs(1));
        if interrupt.load(Ordering::Relaxed) {
            return Ok(ExitCode::SUCCESS);
        }
    }
}

/// How the other hosts of a topology are asked.
struct Remote {
    /// A session that reaches every node of the other hosts.
    session: zenoh::Session,
    /// This host.
    here: String,
    /// The hosts asked.
    others: Vec<String>,
}

/// The session to the other hosts' nodes; `None` when the topology's nodes are all on this
/// host.
fn remote_session(t: &Topology, place: &PlaceArgs) -> anyhow::Result<Option<Remote>> {
    let mut hosts_used: Vec<&str> = t.nodes.iter().map(|n| n.host.as_str()).collect();
    hosts_used.sort_unstable();
    hosts_used.dedup();
    let here = match (&place.host, hosts_used.as_slice()) {
        (Some(h), _) => h.clone(),
        (None, [] | [_]) => return Ok(None),
        (None, _) => anyhow::bail!(
            "`{}` places nodes on several hosts ({}): say which one this machine is with --host",
            t.name,
            hosts_used.join(", ")
        ),
    };
    let others: Vec<String> = hosts_used
        .iter()
        .filter(|h| **h != here)
        .map(|h| (*h).to_owned())
        .collect();
    if others.is_empty() {
        return Ok(None);
    }
    let config = hosts::coordinator_config(t, &here, place.certs.as_deref())
        .build()
        .map_err(anyhow::Error::msg)?;
    let session = zenoh::open(config)
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))
        .context("opening a zenoh session to the other hosts")?;
    // Give the links to the other hosts a moment to come up before asking.
    std::thread::sleep(Duration::from_millis(300));
    Ok(Some(Remote {
        session,
        here,
        others,
    }))
}

/// The table `runtime status` prints.
pub fn render(found: &Found, topology: Option<&Topology>, asked: Option<&Vec<String>>) -> String {
    let mut s = String::new();
    if found.nodes.is_empty() {
        let _ = match topology {
            Some(t) => writeln!(s, "`{}` is not running (no node answered)", t.name),
            None => writeln!(s, "no topology is running on this host"),
        };
    }
    for n in &found.nodes {
        let clock = match n.sim_time_s {
            Some(t) => format!("sim clock at {t:.1} s"),
            None => format!("{} clock", n.clock),
        };
        let _ = writeln!(
            s,
            "{} · node {} on {} (pid {}, {clock}, up {:.1} s, via {})",
            n.topology, n.node, n.host, n.pid, n.uptime_s, n.via
        );
        let _ = writeln!(
            s,
            "  {:<18} {:<8} {:<14} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>6} {:>6} {:>5}  last error",
            "actor",
            "class",
            "trigger",
            "rate Hz",
            "ticks",
            "p50 µs",
            "p99 µs",
            "max µs",
            "wake p99",
            "misses",
            "drops",
            "swaps"
        );
        for a in &n.actors {
            let _ = writeln!(
                s,
                "  {:<18} {:<8} {:<14} {:>9.1} {:>9} {:>9} {:>9} {:>9} {:>9} {:>6} {:>6} {:>5}  {}",
                a.name,
                a.class,
                a.trigger,
                a.rate_hz,
                a.ticks,
                micros(a.tick_p50_us),
                micros(a.tick_p99_us),
                micros(a.tick_max_us),
                micros(a.wake_p99_us),
                a.deadline_misses,
                a.queue_drops,
                a.swaps,
                last_error(a)
            );
            if !a.models.is_empty() {
                let models: Vec<String> =
                    a.models.iter().map(|(m, v)| format!("{m} v{v}")).collect();
                let _ = writeln!(s, "  {:<18} runs {}", "", models.join(", "));
            }
            if let Some(p) = &a.progress {
                let _ = writeln!(s, "  {:<18} {p}", "");
            }
        }
        let _ = writeln!(s);
    }
    if let (Some(t), Some(asked)) = (topology, asked) {
        let answered = |h: &str| found.nodes.iter().any(|n| n.host == h);
        for host in asked.iter().filter(|h| !answered(h)) {
            let nodes: Vec<&str> = t
                .nodes
                .iter()
                .filter(|n| &n.host == host)
                .map(|n| n.name.as_str())
                .collect();
            let _ = writeln!(
                s,
                "host {host}: no answer from its nodes ({}); not running, unreachable, or refused",
                nodes.join(", ")
            );
        }
    }
    for u in &found.unreadable {
        let _ = writeln!(s, "skipped: {u}");
    }
    s
}

fn micros(v: Option<f64>) -> String {
    v.map_or_else(|| "-".to_owned(), |v| format!("{v:.1}"))
}

fn last_error(a: &runtime_core::status::ActorStatus) -> String {
    let mut out = String::new();
    if a.disabled {
        out.push_str("[disabled] ");
    }
    match (&a.last_error, a.last_error_age_s) {
        (Some(e), Some(age)) => {
            let _ = write!(out, "{e} ({age:.0} s ago");
            if a.errors + a.refused > 1 {
                let _ = write!(out, "; {} errors, {} refused", a.errors, a.refused);
            }
            out.push(')');
        }
        (Some(e), None) => out.push_str(e),
        _ => out.push('-'),
    }
    out
}
