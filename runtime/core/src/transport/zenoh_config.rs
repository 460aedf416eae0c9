//! zenoh session configuration, built from a topology's host instead of a hand-written file.
//!
//! A session never scouts (no multicast, no gossip): it talks to exactly the endpoints its host
//! lists, so tests on one machine never find each other by accident and a lab network shows
//! only what the topology says. Connecting retries forever in the background, so a host can
//! start before its peers. TLS and access control are added by [`SessionConfig::tls`] and
//! [`SessionConfig::access_control`]; `deploy/zenoh/` holds the same settings as JSON5
//! templates for hand-run zenoh routers.

use std::path::PathBuf;

use serde_json::{Value, json};

/// A zenoh peer or router.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Talks directly to its peers (the default).
    Peer,
    /// Routes for others (larger deployments).
    Router,
    /// Only talks to one router.
    Client,
}

/// Certificates for TLS with mutual authentication.
#[derive(Clone, Debug, PartialEq)]
pub struct TlsFiles {
    /// The certificate authority every host trusts (PEM).
    pub ca: PathBuf,
    /// This host's certificate, signed by `ca` (PEM); its common name is the host's identity.
    pub cert: PathBuf,
    /// This host's private key (PEM).
    pub key: PathBuf,
}

/// Everything a session needs.
#[derive(Clone, Debug, PartialEq)]
pub struct SessionConfig {
    /// Peer, router or client.
    pub mode: Mode,
    /// Endpoints listened on (`tcp/0.0.0.0:7447`, `tls/...`).
    pub listen: Vec<String>,
    /// Endpoints connected to.
    pub connect: Vec<String>,
    /// TLS settings, if any link uses `tls/`.
    pub tls: Option<TlsFiles>,
    /// zenoh's `access_control` section, if any.
    pub access_control: Option<Value>,
}

impl SessionConfig {
    /// A peer with these endpoints, no TLS, no access control.
    pub fn peer(listen: Vec<String>, connect: Vec<String>) -> Self {
        Self {
            mode: Mode::Peer,
            listen,
            connect,
            tls: None,
            access_control: None,
        }
    }

    /// The configuration as zenoh's JSON tree.
    pub fn to_json(&self) -> Value {
        let mode = match self.mode {
            Mode::Peer => "peer",
            Mode::Router => "router",
            Mode::Client => "client",
        };
        let mut config = json!({
            "mode": mode,
            "listen": { "endpoints": self.listen },
            "connect": {
                "endpoints": self.connect,
                // Keep trying: a host may start before the others.
                "timeout_ms": -1,
                "exit_on_failure": false,
            },
            "scouting": {
                "multicast": { "enabled": false },
                "gossip": { "enabled": false },
                // Nothing to scout for: return from open at once (links come up behind it).
                "delay": 0,
            },
        });
        if let Some(tls) = &self.tls {
            let path = |p: &PathBuf| p.display().to_string();
            config["transport"] = json!({ "link": { "tls": {
                "root_ca_certificate": path(&tls.ca),
                "listen_private_key": path(&tls.key),
                "listen_certificate": path(&tls.cert),
                "connect_private_key": path(&tls.key),
                "connect_certificate": path(&tls.cert),
                "enable_mtls": true,
                "verify_name_on_connect": false,
            }}});
        }
        if let Some(acl) = &self.access_control {
            config["access_control"] = acl.clone();
        }
        config
    }

    /// The zenoh configuration.
    pub fn build(&self) -> Result<zenoh::Config, String> {
        let mut config = zenoh::Config::default();
        let Value::Object(sections) = self.to_json() else {
            return Err("zenoh configuration is not an object".into());
        };
        for (key, value) in sections {
            insert(&mut config, &key, &value)?;
        }
        Ok(config)
    }
}

/// Inserts `value` at `key`, descending into objects so that zenoh's defaults for the keys
/// not given are kept.
fn insert(config: &mut zenoh::Config, key: &str, value: &Value) -> Result<(), String> {
    match value {
        Value::Object(fields) if !fields.is_empty() && key != "access_control" => {
            for (k, v) in fields {
                insert(config, &format!("{key}/{k}"), v)?;
            }
            Ok(())
        }
        _ => config
            .insert_json5(key, &value.to_string())
            .map_err(|e| format!("zenoh configuration `{key}`: {e}")),
    }
}
