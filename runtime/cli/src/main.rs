//! `runtime`: check, run, list and draw topologies.
//!
//! Errors from the library arrive as typed errors and are printed here, at the edge, with
//! `anyhow`; a topology's diagnostics are printed one per line as `file:line:col: message`.

mod certs;
mod hosts;
mod kinds;
mod lockstep;
mod logging;
mod messages;
mod plot;
mod recording;
mod status;
mod summary;
mod supervisor;
mod swap;

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::Context as _;
use clap::{Parser, Subcommand, ValueEnum};
use runtime_core::exec::{self, RunOptions, RunReport};
use runtime_core::topology::{self, ClockMode, Topology, TopologyError};

use recording::{finish_recording, node_recording, report, report_after_run, start_recording};

/// Default simulated duration when neither the command line nor the topology gives one.
const DEFAULT_SIM_SECONDS: f64 = 60.0;

/// Run robot control systems as graphs of actors.
#[derive(Parser)]
#[command(name = "runtime", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Validate a topology and show its actors, classes, rates and links.
    Check {
        /// The topology file.
        file: PathBuf,
        #[command(flatten)]
        place: hosts::PlaceArgs,
    },
    /// Start a topology.
    Up {
        /// The topology file.
        file: PathBuf,
        /// Stop after this many seconds (simulated seconds with --sim).
        #[arg(long, value_parser = positive_seconds, allow_negative_numbers = true)]
        duration: Option<f64>,
        /// Run deterministically on simulated time, in one process.
        #[arg(long)]
        sim: bool,
        /// Override the topology's seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Run under another name, so that two copies of a topology run side by side.
        #[arg(long)]
        name: Option<String>,
        /// Run every node in this one process (the default starts one process per node).
        #[arg(long)]
        one_process: bool,
        /// Record topics to this MCAP file (the topology's `record:` section says which; all by
        /// default). With several nodes, each writes FILE with its node's name before `.mcap`.
        #[arg(long)]
        record: Option<PathBuf>,
        #[command(flatten)]
        place: hosts::PlaceArgs,
    },
    /// Run one node of a topology in this process (`runtime up` starts these itself).
    Node {
        /// The topology file.
        file: PathBuf,
        /// The node to run.
        #[arg(long)]
        node: String,
        /// Stop after this many seconds.
        #[arg(long, value_parser = positive_seconds, allow_negative_numbers = true)]
        duration: Option<f64>,
        /// Override the topology's seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Run under another name (as `up --name`).
        #[arg(long)]
        name: Option<String>,
        /// Take simulated time from a coordinator on stdin (`runtime up` of a deterministic
        /// topology starts its nodes this way).
        #[arg(long)]
        lockstep: bool,
        /// Record this node's topics to this MCAP file.
        #[arg(long)]
        record: Option<PathBuf>,
        #[command(flatten)]
        place: hosts::PlaceArgs,
    },
    /// Show the live status of running topologies: each actor's rate, tick p50/p99/max,
    /// deadline misses, queue drops, swaps and last error.
    Status(status::StatusArgs),
    /// Push a weights file into a running policy (hot swap between two ticks).
    Swap(swap::SwapArgs),
    /// Return a running policy to its previous weights.
    Rollback(swap::RollbackArgs),
    /// Make an Ed25519 key pair for signing weights (`weights.key`, `weights.pub`).
    Keygen {
        /// The folder to write the keys into.
        #[arg(long)]
        out: PathBuf,
    },
    /// List the actor kinds, with their ports and parameters.
    Kinds {
        /// Show only this kind.
        name: Option<String>,
    },
    /// Print the byte layout of every message type (for clients in other languages).
    Messages,
    /// Run a topology deterministically with some actors replaced by a recording of them.
    Replay {
        /// The recording (from `up --record`).
        recording: PathBuf,
        /// The topology to feed.
        file: PathBuf,
        /// The actors to replace (comma-separated); default: every periodic actor whose
        /// outputs are all in the recording.
        #[arg(long, value_delimiter = ',')]
        actors: Option<Vec<String>>,
        /// Simulated seconds to run; default: the recording's length.
        #[arg(long, value_parser = positive_seconds, allow_negative_numbers = true)]
        duration: Option<f64>,
    },
    /// Draw a recorded run's figures (PNG and SVG) and write its summary table (Markdown, CSV).
    Report {
        /// The recording(s): one file, or one per node of a run split over processes.
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// The folder to write into.
        #[arg(long)]
        out: PathBuf,
    },
    /// Make a certificate authority and a certificate per host (TLS between hosts).
    Certs {
        /// The folder to write `ca.pem` and `<host>.pem` / `<host>.key` into.
        #[arg(long)]
        out: PathBuf,
        /// The hosts, comma-separated (default: the hosts of --topology).
        #[arg(long, value_delimiter = ',')]
        hosts: Vec<String>,
        /// Take the hosts, and the addresses of their endpoints, from this topology.
        #[arg(long)]
        topology: Option<PathBuf>,
    },
    /// Draw a topology as a graph.
    Graph {
        /// The topology file.
        file: PathBuf,
        /// Output format.
        #[arg(long, value_enum, default_value_t = GraphFormat::Dot)]
        format: GraphFormat,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum GraphFormat {
    /// Graphviz DOT (`dot -Tsvg`).
    Dot,
    /// Mermaid flowchart (GitHub renders it).
    Mermaid,
}

fn positive_seconds(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .parse()
        .map_err(|_| format!("`{s}` is not a number of seconds"))?;
    if v.is_finite() && v > 0.0 && v < 1e9 {
        Ok(v)
    } else {
        Err(format!(
            "duration must be a finite number of seconds > 0, found {s}"
        ))
    }
}

fn main() -> ExitCode {
    logging::init();
    match run(Cli::parse()) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {}", error_chain(&e));
            ExitCode::FAILURE
        }
    }
}

/// An error and its causes, `: `-separated, leaving out a cause whose text the message before
/// it already shows (the runtime's errors embed their source: `building actor `x`: why`).
fn error_chain(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if out.contains(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

fn load(file: &Path) -> Result<Option<Topology>, anyhow::Error> {
    let registry = actors::registry();
    match topology::load(file, &registry) {
        Ok(t) => Ok(Some(t)),
        Err(TopologyError::Invalid(diags)) => {
            for d in &diags {
                eprintln!("error: {d}");
            }
            eprintln!(
                "{}: {} error(s); nothing was started",
                file.display(),
                diags.len()
            );
            Ok(None)
        }
        Err(e) => Err(e.into()),
    }
}

fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Check { file, place } => {
            let Some(mut t) = load(&file)? else {
                return Ok(ExitCode::FAILURE);
            };
            place.apply(&mut t)?;
            print!("{}", summary::render(&t));
            println!("ok: {} is valid", file.display());
        }
        Command::Up {
            file,
            duration,
            sim,
            seed,
            name,
            one_process,
            record,
            place,
        } => {
            let Some(mut t) = load(&file)? else {
                return Ok(ExitCode::FAILURE);
            };
            override_identity(&mut t, seed, name.as_deref())?;
            place.apply(&mut t)?;
            let interrupt = install_ctrlc()?;
            let record = record.or_else(|| t.record.as_ref().and_then(|r| r.path.clone()));
            if t.nodes.len() > 1 && !one_process {
                let sim = sim || t.clock == ClockMode::Sim;
                let ids = Identity {
                    seed,
                    name: name.as_deref(),
                    record: record.as_deref(),
                    place: &place,
                };
                return up_nodes(&t, &file, duration, sim, &ids, &interrupt);
            }
            let simulated = sim || t.clock == ClockMode::Sim;
            let recorder = start_recording(&t, record.as_deref(), simulated)?;
            let report = up(&t, duration, sim, interrupt, recorder.clone());
            finish_recording(recorder, record.as_deref())?;
            println!("{}", report?);
            if let Some(path) = &record {
                report_after_run(std::slice::from_ref(path));
            }
        }
        Command::Node {
            file,
            node,
            duration,
            seed,
            name,
            lockstep,
            record,
            place,
        } => {
            let Some(mut t) = load(&file)? else {
                return Ok(ExitCode::FAILURE);
            };
            override_identity(&mut t, seed, name.as_deref())?;
            place.apply(&mut t)?;
            let interrupt = install_ctrlc()?;
            let recorder = start_recording(&t, record.as_deref(), lockstep)?;
            let run = NodeRun {
                duration,
                lockstep,
                certs: place.certs.clone(),
            };
            let code = run_node(&t, &node, &run, interrupt, recorder.clone());
            finish_recording(recorder, record.as_deref())?;
            return code;
        }
        Command::Status(args) => {
            let topology = match &args.file {
                Some(file) => {
                    let Some(mut t) = load(file)? else {
                        return Ok(ExitCode::FAILURE);
                    };
                    override_identity(&mut t, None, args.name.as_deref())?;
                    args.place.apply(&mut t)?;
                    Some(t)
                }
                None => None,
            };
            return status::run(&args, topology.as_ref(), &install_ctrlc()?);
        }
        Command::Swap(args) => {
            let Some(mut t) = load(&args.target.file)? else {
                return Ok(ExitCode::FAILURE);
            };
            override_identity(&mut t, None, args.target.name.as_deref())?;
            return swap::swap(&args, &t);
        }
        Command::Rollback(args) => {
            let Some(mut t) = load(&args.target.file)? else {
                return Ok(ExitCode::FAILURE);
            };
            override_identity(&mut t, None, args.target.name.as_deref())?;
            return swap::rollback(&args, &t);
        }
        Command::Keygen { out } => swap::keygen(&out)?,
        Command::Kinds { name } => {
            let registry = actors::registry();
            if let Some(name) = &name
                && registry.get(name).is_none()
            {
                let hint = registry
                    .nearest(name)
                    .map(|n| format!("; did you mean `{n}`?"))
                    .unwrap_or_default();
                anyhow::bail!("unknown actor kind `{name}`{hint}");
            }
            print!("{}", kinds::render(&registry, name.as_deref()));
        }
        Command::Messages => print!("{}", messages::render(&actors::registry())),
        Command::Report { files, out } => return report(&files, &out),
        Command::Replay {
            recording,
            file,
            actors,
            duration,
        } => {
            let Some(t) = load(&file)? else {
                return Ok(ExitCode::FAILURE);
            };
            let (messages, complete) = runtime_core::record::read(&recording)?;
            if !complete {
                tracing::warn!(
                    "{} ends early: replaying its {} complete messages",
                    recording.display(),
                    messages.len()
                );
            }
            let registry = actors::registry();
            let replay = runtime_core::exec::replay::Replay::new(
                &t,
                &messages,
                actors.as_deref(),
                &registry,
            )
            .map_err(|e| anyhow::anyhow!("{}: {e}", recording.display()))?;
            let end = messages.iter().map(|m| m.log_time).max().unwrap_or(0);
            let duration = duration
                .map(Duration::from_secs_f64)
                .unwrap_or(Duration::from_nanos(end));
            tracing::info!(
                "replaying {} in place of {} for {:.3} s of simulated time",
                recording.display(),
                replay.actors().join(", "),
                duration.as_secs_f64()
            );
            let options = RunOptions {
                duration: Some(duration),
                interrupt: install_ctrlc()?,
                replay: Some(Arc::new(replay)),
                ..Default::default()
            };
            println!("{}", exec::sim::run(&t, &registry, &options)?);
        }
        Command::Certs {
            out,
            hosts,
            topology,
        } => {
            let mut list: Vec<(String, Vec<String>)> =
                hosts.into_iter().map(|h| (h, Vec::new())).collect();
            if let Some(file) = topology {
                let Some(t) = load(&file)? else {
                    return Ok(ExitCode::FAILURE);
                };
                for h in &t.hosts {
                    let names = h
                        .listen
                        .iter()
                        .filter_map(|e| certs::endpoint_address(e))
                        .collect();
                    list.push((h.name.clone(), names));
                }
            }
            certs::make(&out, &list)?;
        }
        Command::Graph { file, format } => {
            let Some(t) = load(&file)? else {
                return Ok(ExitCode::FAILURE);
            };
            match format {
                GraphFormat::Dot => print!("{}", runtime_core::graph::dot(&t)),
                GraphFormat::Mermaid => print!("{}", runtime_core::graph::mermaid(&t)),
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Writes the report of a recorded run next to the recording (`DIR/report/`), if this build
/// knows the system; says where.
/// Stops on the first Ctrl-C (or SIGTERM); exits at once on the second.
fn install_ctrlc() -> anyhow::Result<Arc<AtomicBool>> {
    let interrupt = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&interrupt);
    ctrlc::set_handler(move || {
        if flag.swap(true, Ordering::SeqCst) {
            eprintln!("second Ctrl-C: exiting without running stop hooks");
            std::process::exit(130);
        }
        eprintln!("stopping (Ctrl-C again to exit at once)...");
    })
    .context("installing the Ctrl-C handler")?;
    Ok(interrupt)
}

fn override_identity(
    t: &mut Topology,
    seed: Option<u64>,
    name: Option<&str>,
) -> anyhow::Result<()> {
    if let Some(seed) = seed {
        t.seed = seed;
    }
    if let Some(name) = name {
        let ok = !name.is_empty()
            && name.len() <= 64
            && name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        if !ok {
            anyhow::bail!(
                "--name `{name}`: use 1 to 64 letters, digits, `_` or `-` (it becomes part of every topic name)"
            );
        }
        t.name = name.to_owned();
    }
    Ok(())
}

/// What `up` passes on to every node process.
struct Identity<'a> {
    seed: Option<u64>,
    name: Option<&'a str>,
    record: Option<&'a Path>,
    place: &'a hosts::PlaceArgs,
}

/// Starts a recorder if `path` is given, for the topics the topology's `record:` names.
fn up_nodes(
    t: &Topology,
    file: &Path,
    duration: Option<f64>,
    sim: bool,
    ids: &Identity<'_>,
    interrupt: &Arc<AtomicBool>,
) -> anyhow::Result<ExitCode> {
    let duration = duration.map(Duration::from_secs_f64).or(t.duration);
    let mut args = Vec::new();
    if let Some(seed) = ids.seed {
        args.extend(["--seed".to_owned(), seed.to_string()]);
    }
    if let Some(name) = ids.name {
        args.extend(["--name".to_owned(), name.to_owned()]);
    }
    args.extend(ids.place.forward());
    let whole = t;
    let local = ids.place.local_nodes(t)?;
    let t = &local;
    let mut launch = supervisor::Launch {
        exe: supervisor::current_exe()?,
        file: file.to_owned(),
        args,
        deadline: None,
        record: ids.record.map(|p| {
            let p = p.to_owned();
            Box::new(move |node: &str| node_recording(&p, node)) as _
        }),
    };
    if sim {
        let duration = duration.unwrap_or_else(|| {
            tracing::info!("no duration given: simulating {DEFAULT_SIM_SECONDS} s");
            Duration::from_secs_f64(DEFAULT_SIM_SECONDS)
        });
        tracing::info!(
            "running `{}` deterministically for {:.3} s of simulated time (seed {}), {} nodes, one process each",
            t.name,
            duration.as_secs_f64(),
            t.seed,
            t.nodes.len()
        );
        let host = local.nodes[0].host.clone();
        if host != exec::hosts::coordinator_host(whole) {
            // Another host coordinates: run this host's nodes, driven from there over zenoh.
            launch.args.push("--lockstep".to_owned());
            tracing::info!(
                "`{}` runs in lockstep, coordinated from host `{}`: starting this host's nodes",
                t.name,
                exec::hosts::coordinator_host(whole)
            );
            let outcome = supervisor::run(t, &launch, interrupt)?;
            return Ok(if outcome.success {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            });
        }
        let place = lockstep::Coordination {
            host: &host,
            certs: ids.place.certs.as_deref(),
        };
        let outcome = lockstep::run(whole, &launch, duration, interrupt, &place)?;
        println!(
            "run ended after {:.3} s ({:?}) in {} lockstep rounds",
            outcome.elapsed.as_secs_f64(),
            outcome.stop,
            outcome.steps
        );
        println!("messages published: {}", outcome.messages);
        println!("trace digest: {}", outcome.digest);
        if let Some(path) = ids.record {
            let files: Vec<PathBuf> = t
                .nodes
                .iter()
                .map(|n| node_recording(path, &n.name))
                .collect();
            report_after_run(&files);
        }
        return Ok(ExitCode::SUCCESS);
    }
    launch.deadline = duration.map(|d| std::time::Instant::now() + d);
    tracing::info!(
        "starting `{}`: {} nodes, one process each",
        t.name,
        t.nodes.len()
    );
    let outcome = supervisor::run(t, &launch, interrupt)?;
    if let Some(path) = ids.record {
        let files: Vec<PathBuf> = t
            .nodes
            .iter()
            .map(|n| node_recording(path, &n.name))
            .collect();
        report_after_run(&files);
    }
    Ok(if outcome.success {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// How `runtime node` runs its node.
struct NodeRun {
    duration: Option<f64>,
    lockstep: bool,
    certs: Option<PathBuf>,
}

fn run_node(
    t: &Topology,
    node: &str,
    run: &NodeRun,
    interrupt: Arc<AtomicBool>,
    recorder: Option<Arc<runtime_core::record::Recorder>>,
) -> anyhow::Result<ExitCode> {
    let (duration, lockstep) = (run.duration, run.lockstep);
    if !t.nodes.iter().any(|n| n.name == node) {
        let names: Vec<&str> = t.nodes.iter().map(|n| n.name.as_str()).collect();
        anyhow::bail!(
            "`{}` has no node `{node}`; its nodes are: {}",
            t.name,
            names.join(", ")
        );
    }
    if t.clock == ClockMode::Sim && !lockstep {
        anyhow::bail!(
            "`{}` runs on simulated time: its nodes take their time from `runtime up`, which starts them with --lockstep",
            t.name
        );
    }
    let registry = actors::registry();
    let options = RunOptions {
        duration: duration.map(Duration::from_secs_f64).or(t.duration),
        interrupt,
        node: Some(node.to_owned()),
        taps: recorder
            .into_iter()
            .map(|r| r as Arc<dyn runtime_core::transport::Tap>)
            .collect(),
        on_ready: (!lockstep).then(|| -> Arc<dyn Fn() + Send + Sync> {
            Arc::new(|| {
                let mut out = std::io::stdout().lock();
                let _ = writeln!(out, "@ready");
                let _ = out.flush();
            })
        }),
        replay: None,
        certificates: run.certs.clone(),
        status: true,
    };
    if lockstep {
        let host = runtime_core::topology::hosts::host_of(t, node).unwrap_or_default();
        let remote = host != exec::hosts::coordinator_host(t);
        let mut report = if remote {
            exec::lockstep::run_node(t, &registry, &options, |z| {
                let z = z.ok_or_else(|| {
                    exec::RunError::Transport(format!(
                        "node `{node}` is on another host than the lockstep coordinator but \
                         exchanges no messages with it, so it cannot be reached"
                    ))
                })?;
                let (commands, replies) =
                    exec::lockstep_remote::node_end(z.session(), &t.name, node)
                        .map_err(exec::RunError::Transport)?;
                // For this host's supervisor: the node is built and waits for the coordinator.
                println!("@ready");
                Ok((std::io::BufReader::new(commands), replies))
            })?
        } else {
            exec::lockstep::run_node(t, &registry, &options, |_| {
                Ok((std::io::stdin().lock(), std::io::stdout()))
            })?
        };
        // The coordinator prints the run's digest, over every node's.
        report.digest = None;
        println!("{report}");
        if remote {
            println!("@stopped {}", stop_name(report.stop));
        }
        return Ok(ExitCode::SUCCESS);
    }
    let report = exec::wall::run(t, &registry, &options)?;
    println!("{report}");
    println!("@stopped {}", stop_name(report.stop));
    Ok(ExitCode::SUCCESS)
}

fn stop_name(stop: exec::StopReason) -> &'static str {
    match stop {
        exec::StopReason::Duration => "duration",
        exec::StopReason::Requested => "requested",
        exec::StopReason::Interrupted => "interrupted",
        exec::StopReason::Idle => "idle",
    }
}

fn up(
    t: &Topology,
    duration: Option<f64>,
    sim: bool,
    interrupt: Arc<AtomicBool>,
    recorder: Option<Arc<runtime_core::record::Recorder>>,
) -> anyhow::Result<RunReport> {
    let mut options = RunOptions {
        interrupt,
        taps: recorder
            .into_iter()
            .map(|r| r as Arc<dyn runtime_core::transport::Tap>)
            .collect(),
        status: true,
        ..Default::default()
    };
    let registry = actors::registry();
    let duration = duration.map(Duration::from_secs_f64).or(t.duration);
    let report = if sim || t.clock == ClockMode::Sim {
        let duration = duration.unwrap_or_else(|| {
            tracing::info!("no duration given: simulating {DEFAULT_SIM_SECONDS} s");
            Duration::from_secs_f64(DEFAULT_SIM_SECONDS)
        });
        tracing::info!(
            "running `{}` deterministically for {:.3} s of simulated time (seed {})",
            t.name,
            duration.as_secs_f64(),
            t.seed
        );
        options.duration = Some(duration);
        exec::sim::run(t, &registry, &options)?
    } else {
        match duration {
            Some(d) => tracing::info!(
                "running `{}` for {:.3} s (Ctrl-C stops)",
                t.name,
                d.as_secs_f64()
            ),
            None => tracing::info!("running `{}` until Ctrl-C", t.name),
        }
        options.duration = duration;
        exec::wall::run(t, &registry, &options)?
    };
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::error_chain;
    use runtime_core::BuildError;
    use runtime_core::exec::RunError;

    #[test]
    fn a_cause_the_message_shows_is_not_repeated_and_others_are_kept() {
        let e = anyhow::Error::from(RunError::Build {
            actor: "controller".into(),
            source: BuildError::Invalid("no driver".into()),
        });
        assert_eq!(error_chain(&e), "building actor `controller`: no driver");
        let e = anyhow::Error::from(std::io::Error::other("disk full")).context("writing x");
        assert_eq!(error_chain(&e), "writing x: disk full");
    }
}
