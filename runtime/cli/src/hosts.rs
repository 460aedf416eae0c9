//! Command-line placement: which host this machine is, and nodes moved between hosts.
//!
//! One topology serves a laptop and a lab: `--place NODE=HOST` moves a node without editing
//! the file, and `--host NAME` says which of the file's hosts this machine is, so `up` starts
//! only that host's nodes. Every machine of a run must be given the same `--place` options
//! (endpoints follow from placement); `up` passes them on to its node processes.

use std::path::PathBuf;

use anyhow::bail;
use runtime_core::topology::Topology;

/// Placement options shared by `check`, `up` and `node`.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct PlaceArgs {
    /// Which of the topology's hosts this machine is; `up` starts only its nodes.
    #[arg(long)]
    pub host: Option<String>,
    /// Place a node on another host than the file says (repeatable).
    #[arg(long = "place", value_name = "NODE=HOST")]
    pub place: Vec<String>,
    /// Folder with the certificates (`ca.pem`, `<host>.pem`, `<host>.key`), instead of the
    /// one named under `security:`.
    #[arg(long, value_name = "DIR")]
    pub certs: Option<PathBuf>,
}

impl PlaceArgs {
    /// Applies the `--place` overrides to `t` and checks `--host`.
    pub fn apply(&self, t: &mut Topology) -> anyhow::Result<()> {
        for p in &self.place {
            let Some((node, host)) = p.split_once('=') else {
                bail!("--place `{p}`: expected NODE=HOST");
            };
            t.place(node, host).map_err(anyhow::Error::msg)?;
        }
        if let Some(host) = &self.host
            && !t.hosts.iter().any(|h| &h.name == host)
        {
            let known: Vec<&str> = t.hosts.iter().map(|h| h.name.as_str()).collect();
            bail!(
                "--host `{host}`: `{}` has no such host (hosts: {})",
                t.name,
                known.join(", ")
            );
        }
        Ok(())
    }

    /// The arguments that give a node process the same placement.
    pub fn forward(&self) -> Vec<String> {
        let mut args = Vec::new();
        for p in &self.place {
            args.extend(["--place".to_owned(), p.clone()]);
        }
        if let Some(c) = &self.certs {
            args.extend(["--certs".to_owned(), c.display().to_string()]);
        }
        args
    }

    /// `t` reduced to the nodes this machine runs: those of `--host`, or of the only host
    /// that has nodes.
    pub fn local_nodes(&self, t: &Topology) -> anyhow::Result<Topology> {
        let mut used: Vec<&str> = t.nodes.iter().map(|n| n.host.as_str()).collect();
        used.sort_unstable();
        used.dedup();
        let host = match (&self.host, used.as_slice()) {
            (Some(h), _) => h.clone(),
            (None, [only]) => (*only).to_owned(),
            (None, _) => bail!(
                "`{}` places nodes on several hosts ({}): say which one this machine is with --host",
                t.name,
                used.join(", ")
            ),
        };
        let mut local = t.clone();
        local.nodes.retain(|n| n.host == host);
        if local.nodes.is_empty() {
            bail!("host `{host}` runs no node of `{}`", t.name);
        }
        let remote: Vec<String> = t
            .nodes
            .iter()
            .filter(|n| n.host != host)
            .map(|n| format!("`{}` on `{}`", n.name, n.host))
            .collect();
        if !remote.is_empty() {
            tracing::info!(
                "this is host `{host}`; the other nodes join from their hosts: {}",
                remote.join(", ")
            );
        }
        Ok(local)
    }
}
