//! `runtime swap`, `runtime rollback`, `runtime keygen`: new weights into a running policy, back
//! to the previous ones, and the keys that sign them.
//!
//! Both commands reach the actor through its control service on this host (iceoryx2, see
//! `runtime_core::swap`) and read the answer from the actor's status (`runtime status`): its
//! swap and refusal counts, the versions it runs and its last error.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context as _, bail};
use runtime_core::status::ActorStatus;
use runtime_core::status::discover;
use runtime_core::swap::{self, ControlSender, SigningKey, offer};
use runtime_core::topology::Topology;

/// Which running actor.
#[derive(clap::Args)]
pub struct Target {
    /// The topology file of the running system.
    pub file: PathBuf,
    /// The actor that takes the weights.
    #[arg(long, default_value = "policy")]
    pub actor: String,
    /// The run's name, if it was started with `up --name`.
    #[arg(long)]
    pub name: Option<String>,
    /// How long to wait for the actor's answer, seconds.
    #[arg(long, default_value_t = 10.0, value_parser = crate::positive_seconds, allow_negative_numbers = true)]
    pub wait: f64,
}

/// `runtime swap`'s arguments.
#[derive(clap::Args)]
pub struct SwapArgs {
    #[command(flatten)]
    pub target: Target,
    /// The weights: a safetensors file whose metadata names the model, its architecture and a
    /// version (the trainers write such files).
    pub weights: PathBuf,
    /// Sign the offer with this Ed25519 private key (`runtime keygen`), for policies that only
    /// take signed weights.
    #[arg(long)]
    pub sign: Option<PathBuf>,
    /// Offer it as this version (it must be newer than the one running).
    #[arg(long)]
    pub version: Option<u64>,
}

/// `runtime rollback`'s arguments.
#[derive(clap::Args)]
pub struct RollbackArgs {
    #[command(flatten)]
    pub target: Target,
    /// The model to roll back (default: every model of the actor).
    #[arg(long)]
    pub model: Option<String>,
}

fn check_actor(t: &Topology, actor: &str) -> anyhow::Result<()> {
    if !t.actors.iter().any(|a| a.name == actor) {
        let names: Vec<&str> = t.actors.iter().map(|a| a.name.as_str()).collect();
        bail!(
            "topology `{}` has no actor `{actor}` (it has: {})",
            t.name,
            names.join(", ")
        );
    }
    Ok(())
}

/// The actor's status now, if its process publishes one.
fn actor_status(t: &Topology, actor: &str) -> Option<ActorStatus> {
    let found = discover::local(Some(&t.name), Duration::from_secs(2)).ok()?;
    found
        .nodes
        .into_iter()
        .flat_map(|n| n.actors)
        .find(|a| a.name == actor)
}

/// Polls the status until `done` says something changed, or `wait` passes.
fn wait_for(
    t: &Topology,
    actor: &str,
    wait: f64,
    done: impl Fn(&ActorStatus) -> bool,
) -> Option<ActorStatus> {
    let deadline = Instant::now() + Duration::from_secs_f64(wait);
    loop {
        let now = actor_status(t, actor);
        if now.as_ref().is_some_and(&done) || Instant::now() >= deadline {
            return now;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// Offers a weights file to a running actor and reports what it did.
pub fn swap(args: &SwapArgs, t: &Topology) -> anyhow::Result<ExitCode> {
    let target = &args.target;
    check_actor(t, &target.actor)?;
    let raw = std::fs::read(&args.weights)
        .with_context(|| format!("reading {}", args.weights.display()))?;
    let key = args
        .sign
        .as_deref()
        .map(SigningKey::read)
        .transpose()
        .context("--sign")?;
    let meta = offer::metadata(&raw)
        .with_context(|| format!("{} is not a weights file", args.weights.display()))?;
    let bytes = if key.is_some() || args.version.is_some() || !meta.contains_key("digest") {
        swap::seal(&raw, args.version, key.as_ref())
            .with_context(|| format!("sealing {}", args.weights.display()))?
    } else {
        raw
    };
    let o = offer::inspect(&bytes, None).context("the offer")?;
    let before = actor_status(t, &target.actor);
    let Some(before) = before else {
        bail!(
            "no running `{}` with an actor `{}` answers on this host (start it with `runtime up`)",
            t.name,
            target.actor
        );
    };
    let mut sender = ControlSender::connect(&t.name, &target.actor, bytes.len() + 1)
        .map_err(anyhow::Error::msg)?;
    sender.offer(&bytes).map_err(anyhow::Error::msg)?;
    println!(
        "offered {} v{} ({}, {} KiB{}) to {}",
        o.model,
        o.version,
        o.architecture,
        bytes.len() / 1024,
        if key.is_some() { ", signed" } else { "" },
        target.actor
    );
    let after = wait_for(t, &target.actor, target.wait, |a| {
        a.swaps > before.swaps || a.refused > before.refused
    });
    match after {
        Some(a) if a.refused > before.refused => {
            println!(
                "refused: {}",
                a.last_error.as_deref().unwrap_or("(no reason shown)")
            );
            Ok(ExitCode::FAILURE)
        }
        Some(a) if a.swaps > before.swaps => {
            println!("applied: {} runs {}", target.actor, versions(&a));
            Ok(ExitCode::SUCCESS)
        }
        _ => {
            println!(
                "no answer within {} s (in shadow mode the swap waits for its ticks; see `runtime status`)",
                target.wait
            );
            Ok(ExitCode::FAILURE)
        }
    }
}

/// Asks a running actor to return to its previous weights.
pub fn rollback(args: &RollbackArgs, t: &Topology) -> anyhow::Result<ExitCode> {
    let target = &args.target;
    check_actor(t, &target.actor)?;
    let Some(before) = actor_status(t, &target.actor) else {
        bail!(
            "no running `{}` with an actor `{}` answers on this host",
            t.name,
            target.actor
        );
    };
    let model = args.model.clone().unwrap_or_default();
    if !model.is_empty() && !before.models.contains_key(&model) {
        bail!(
            "actor `{}` runs no model `{model}` (it runs: {})",
            target.actor,
            versions(&before)
        );
    }
    let mut sender =
        ControlSender::connect(&t.name, &target.actor, 256).map_err(anyhow::Error::msg)?;
    sender.rollback(&model).map_err(anyhow::Error::msg)?;
    let after = wait_for(t, &target.actor, target.wait, |a| a.models != before.models);
    match after {
        Some(a) if a.models != before.models => {
            println!(
                "rolled back: {} runs {} (was {})",
                target.actor,
                versions(&a),
                versions(&before)
            );
            Ok(ExitCode::SUCCESS)
        }
        _ => {
            println!(
                "nothing changed within {} s: no previous version to return to (it runs {})",
                target.wait,
                versions(&before)
            );
            Ok(ExitCode::FAILURE)
        }
    }
}

fn versions(a: &ActorStatus) -> String {
    if a.models.is_empty() {
        return "no model yet".into();
    }
    a.models
        .iter()
        .map(|(m, v)| format!("{m} v{v}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Writes a signing key pair.
pub fn keygen(out: &std::path::Path) -> anyhow::Result<()> {
    let (key, public) = swap::keys::write_pair(out)?;
    println!("wrote {} (private, mode 0600)", key.display());
    println!(
        "wrote {} (give it to the policy as `swap: {{ trusted_key: ... }}`)",
        public.display()
    );
    Ok(())
}
