//! `runtime up` for a deterministic topology with several nodes: one `runtime node --lockstep`
//! child per node, driven through simulated time by the coordinator of
//! [`runtime_core::exec::lockstep`] over the children's stdin and stdout.
//!
//! A deterministic run cannot restart a node (its state would differ from an uninterrupted
//! run), so a node that dies ends the run with an error naming it.

use std::io::{BufRead, BufReader, Write};
use std::os::unix::process::CommandExt;
use std::process::{Child, ChildStdin, Stdio};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::sync::mpsc::{Receiver, channel};
use std::time::Duration;

use anyhow::Context as _;
use runtime_core::exec::hosts;
use runtime_core::exec::lockstep::{self, LockstepError, LockstepOutcome, NodeLink};
use runtime_core::exec::lockstep_remote::RemoteNode;
use runtime_core::topology::Topology;
use zenoh::Wait as _;

use crate::supervisor::Launch;

struct ChildLink {
    name: String,
    child: Child,
    stdin: ChildStdin,
    lines: Receiver<String>,
}

impl NodeLink for ChildLink {
    fn name(&self) -> &str {
        &self.name
    }
    fn send(&mut self, line: &str) -> Result<(), LockstepError> {
        writeln!(self.stdin, "{line}")
            .and_then(|()| self.stdin.flush())
            .map_err(|_| LockstepError::HungUp(format!("node `{}`", self.name)))
    }
    fn recv(&mut self) -> Result<String, LockstepError> {
        loop {
            let line = self
                .lines
                .recv()
                .map_err(|_| LockstepError::HungUp(format!("node `{}`", self.name)))?;
            if line.starts_with('@') {
                return Ok(line);
            }
            println!("{line}");
        }
    }
}

fn spawn(launch: &Launch, node: &str) -> anyhow::Result<ChildLink> {
    let mut cmd = launch.command(node);
    cmd.arg("--lockstep")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .process_group(0);
    // SAFETY: prctl is async-signal-safe; the child gets SIGTERM if the coordinator dies.
    unsafe {
        cmd.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
    let mut child = cmd
        .spawn()
        .with_context(|| format!("starting node `{node}`"))?;
    let stdin = child.stdin.take().context("node stdin")?;
    let stdout = child.stdout.take().context("node stdout")?;
    let (tx, lines) = channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    Ok(ChildLink {
        name: node.to_owned(),
        child,
        stdin,
        lines,
    })
}

/// Where the coordinator runs: this host, and the certificates for reaching the others.
pub struct Coordination<'a> {
    /// This host.
    pub host: &'a str,
    /// Certificates instead of the topology's.
    pub certs: Option<&'a std::path::Path>,
}

/// How long a node on another host may take to answer.
pub const REMOTE_READY_TIMEOUT: Duration = Duration::from_secs(600);

/// Runs every node of `topology` in lockstep for `duration` of simulated time: this host's as
/// children, the other hosts' (started there by their `runtime up`) over zenoh.
pub fn run(
    topology: &Topology,
    launch: &Launch,
    duration: Duration,
    interrupt: &Arc<AtomicBool>,
    place: &Coordination<'_>,
) -> anyhow::Result<LockstepOutcome> {
    let mut children = Vec::new();
    let mut remote = Vec::new();
    let far = topology.nodes.iter().any(|n| n.host != place.host);
    // The coordinator's own zenoh session, to reach the nodes of the other hosts.
    let session = if far {
        let config = hosts::coordinator_config(topology, place.host, place.certs);
        let config = config.build().map_err(anyhow::Error::msg)?;
        let session = zenoh_open(config)?;
        let token = session
            .liveliness()
            .declare_token(format!("rt/{}/@coordinator", topology.name))
            .wait()
            .map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;
        Some((session, token))
    } else {
        None
    };
    for n in &topology.nodes {
        if n.host != place.host {
            let Some((session, _)) = &session else {
                continue;
            };
            let mut link =
                RemoteNode::open(session, &topology.name, &n.name).map_err(anyhow::Error::msg)?;
            tracing::info!(
                "waiting for node `{}` on host `{}` (start `runtime up` there)",
                n.name,
                n.host
            );
            link.wait_ready(REMOTE_READY_TIMEOUT)?;
            tracing::info!("node `{}` on host `{}` ready", n.name, n.host);
            remote.push(Some(link));
            children.push(None);
            continue;
        }
        let mut link = spawn(launch, &n.name)?;
        let ready = link.recv();
        match ready.as_deref() {
            Ok("@ready") => {
                tracing::info!("node `{}` ready (pid {})", n.name, link.child.id());
            }
            Ok(other) => anyhow::bail!("node `{}` said `{other}` instead of @ready", n.name),
            Err(_) => anyhow::bail!("node `{}` ended before it was ready", n.name),
        }
        children.push(Some(link));
        remote.push(None);
    }
    tracing::info!(
        "all {} nodes of `{}` are up; running them in lockstep on simulated time",
        topology.nodes.len(),
        topology.name
    );
    let names: Vec<&str> = topology.nodes.iter().map(|n| n.name.as_str()).collect();
    let imports = lockstep::imports(topology, &names);
    let mut dyn_links: Vec<&mut dyn NodeLink> = children
        .iter_mut()
        .zip(remote.iter_mut())
        .filter_map(|(c, r)| match (c, r) {
            (Some(c), _) => Some(c as &mut dyn NodeLink),
            (None, Some(r)) => Some(r as &mut dyn NodeLink),
            (None, None) => None,
        })
        .collect();
    let outcome = lockstep::coordinate(&mut dyn_links, &imports, duration, interrupt);
    drop(dyn_links);
    drop(remote);
    // Pass on what each node prints last (its report), then reap it.
    for link in children.into_iter().flatten() {
        drop(link.stdin);
        for line in link.lines.iter() {
            if !line.starts_with('@') {
                println!("{line}");
            }
        }
        let mut child = link.child;
        match child.wait() {
            Ok(s) if s.success() => {}
            Ok(s) => tracing::warn!("node `{}` ended with {s}", link.name),
            Err(e) => tracing::warn!("node `{}`: {e}", link.name),
        }
    }
    drop(session);
    outcome.map_err(|e| anyhow::anyhow!("{e}; a deterministic run cannot go on without every node"))
}

fn zenoh_open(config: zenoh::Config) -> anyhow::Result<zenoh::Session> {
    use zenoh::Wait as _;
    zenoh::open(config)
        .wait()
        .map_err(|e| anyhow::anyhow!("opening the coordinator's zenoh session: {e}"))
}
