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
use runtime_core::exec::lockstep::{self, LockstepError, LockstepOutcome, NodeLink};
use runtime_core::topology::Topology;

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

/// Runs every node of `topology` as a lockstep child for `duration` of simulated time.
pub fn run(
    topology: &Topology,
    launch: &Launch,
    duration: Duration,
    interrupt: &Arc<AtomicBool>,
) -> anyhow::Result<LockstepOutcome> {
    let mut links = Vec::new();
    for n in &topology.nodes {
        let mut link = spawn(launch, &n.name)?;
        let ready = link.recv();
        match ready.as_deref() {
            Ok("@ready") => {
                tracing::info!("node `{}` ready (pid {})", n.name, link.child.id());
            }
            Ok(other) => anyhow::bail!("node `{}` said `{other}` instead of @ready", n.name),
            Err(_) => anyhow::bail!("node `{}` ended before it was ready", n.name),
        }
        links.push(link);
    }
    tracing::info!(
        "all {} nodes of `{}` are up; running them in lockstep on simulated time",
        links.len(),
        topology.name
    );
    let mut dyn_links: Vec<&mut dyn NodeLink> =
        links.iter_mut().map(|l| l as &mut dyn NodeLink).collect();
    let outcome = lockstep::coordinate(&mut dyn_links, duration, interrupt);
    // Pass on what each node prints last (its report), then reap it.
    for link in links {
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
    outcome.map_err(|e| anyhow::anyhow!("{e}; a deterministic run cannot go on without every node"))
}
