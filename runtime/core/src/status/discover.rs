//! Finding running topologies and reading their status (the reader side of `runtime status`).

use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use zenoh::Wait;

use super::NodeStatus;

use super::Svc;

/// What a look found.
#[derive(Debug, Default)]
pub struct Found {
    /// Statuses read, by topology then node.
    pub nodes: Vec<NodeStatus>,
    /// Status services or replies that could not be read (stale, foreign, malformed).
    pub unreadable: Vec<String>,
}

impl Found {
    fn add(&mut self, status: NodeStatus) {
        let same = |n: &NodeStatus| n.topology == status.topology && n.node == status.node;
        if !self.nodes.iter().any(same) {
            self.nodes.push(status);
        }
    }

    fn sort(&mut self) {
        self.nodes
            .sort_by(|a, b| (&a.topology, &a.node).cmp(&(&b.topology, &b.node)));
    }

    /// Adds what `other` found (statuses already here win).
    pub fn merge(&mut self, other: Found) {
        for n in other.nodes {
            self.add(n);
        }
        self.unreadable.extend(other.unreadable);
        self.sort();
    }
}

/// The status services on this host, optionally only those of `topology`, read within
/// `timeout` (each running process publishes every [`super::PERIOD`]).
pub fn local(topology: Option<&str>, timeout: Duration) -> Result<Found, String> {
    let node = super::shm_node()?;
    let mut names = Vec::new();
    Svc::list(node.config(), |details| {
        let name = details.static_details.name().to_string();
        if is_status_service(&name, topology) {
            names.push(name);
        }
        CallbackProgression::Continue
    })
    .map_err(|e| format!("listing iceoryx2 services: {e:?}"))?;
    names.sort();
    let mut found = Found::default();
    let mut readers = Vec::new();
    for name in names {
        let opened = ServiceName::new(&name)
            .map_err(|e| format!("{e:?}"))
            .and_then(|sn| {
                node.service_builder(&sn)
                    .publish_subscribe::<[u8]>()
                    .open()
                    .map_err(|e| format!("{e:?}"))
            })
            .and_then(|s| {
                s.subscriber_builder()
                    .create()
                    .map_err(|e| format!("{e:?}"))
            });
        match opened {
            Ok(sub) => readers.push((name, sub)),
            Err(e) => found.unreadable.push(format!("{name}: {e}")),
        }
    }
    let deadline = Instant::now() + timeout;
    while !readers.is_empty() && Instant::now() < deadline {
        readers.retain(|(name, sub)| {
            let mut newest = None;
            while let Ok(Some(sample)) = sub.receive() {
                newest = Some(sample.payload().to_vec());
            }
            match newest.map(|bytes| parse(&bytes, "iceoryx2")) {
                None => true,
                Some(Ok(s)) => {
                    found.add(s);
                    false
                }
                Some(Err(e)) => {
                    found.unreadable.push(format!("{name}: {e}"));
                    false
                }
            }
        });
        std::thread::sleep(Duration::from_millis(20));
    }
    for (name, _) in readers {
        found.unreadable.push(format!(
            "{name}: no status within {} ms (a stopped process?)",
            timeout.as_millis()
        ));
    }
    found.sort();
    Ok(found)
}

/// The statuses the nodes reachable over `session` give for `topology`, within `timeout`.
pub fn remote(session: &zenoh::Session, topology: &str, timeout: Duration) -> Found {
    let mut found = Found::default();
    let selector = format!("rt/{topology}/@status/*");
    let replies = match session.get(selector.as_str()).timeout(timeout).wait() {
        Ok(r) => r,
        Err(e) => {
            found.unreadable.push(format!("query {selector}: {e}"));
            return found;
        }
    };
    while let Ok(reply) = replies.recv() {
        match reply.result() {
            Ok(sample) => match parse(&sample.payload().to_bytes(), "zenoh") {
                Ok(s) => found.add(s),
                Err(e) => found.unreadable.push(format!("{}: {e}", sample.key_expr())),
            },
            Err(e) => found.unreadable.push(format!(
                "{selector}: {}",
                String::from_utf8_lossy(&e.payload().to_bytes())
            )),
        }
    }
    found.sort();
    found
}

fn is_status_service(name: &str, topology: Option<&str>) -> bool {
    let Some(rest) = name.strip_prefix("rt/") else {
        return false;
    };
    match rest.split_once("/@status/") {
        Some((t, node)) => !node.is_empty() && topology.is_none_or(|want| want == t),
        None => false,
    }
}

fn parse(bytes: &[u8], via: &str) -> Result<NodeStatus, String> {
    let mut s: NodeStatus =
        serde_json::from_slice(bytes).map_err(|e| format!("not a status message ({e})"))?;
    s.via = via.to_owned();
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_services_are_told_from_topics() {
        assert!(is_status_service("rt/h2arm/@status/control", None));
        assert!(is_status_service("rt/h2arm/@status/control", Some("h2arm")));
        assert!(!is_status_service(
            "rt/h2arm/@status/control",
            Some("other")
        ));
        assert!(!is_status_service("rt/h2arm/policy/command", None));
        assert!(!is_status_service("rt/h2arm/@status/", None));
        assert!(!is_status_service("iox/h2arm/@status/x", None));
    }

    #[test]
    fn malformed_status_is_an_error_not_a_panic() {
        assert!(parse(b"{\"topology\": 3}", "zenoh").is_err());
        assert!(parse(&[0xff, 0x00], "iceoryx2").is_err());
    }
}
