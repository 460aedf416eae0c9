//! Logging: the default filter, and zenoh's access-control refusals made visible.
//!
//! zenoh reports a message refused by access control only at TRACE level, among every
//! message it lets through. A small layer listens to just that module and turns each refusal
//! into a warning of ours (the first few per run; the rest are counted), so that an offer from
//! a host that may not publish it shows up in the log without tracing all of zenoh.

use std::sync::atomic::{AtomicU64, Ordering};

use tracing::field::{Field, Visit};
use tracing_subscriber::filter::{EnvFilter, LevelFilter, Targets};
use tracing_subscriber::layer::{Context, SubscriberExt};
use tracing_subscriber::util::SubscriberInitExt;
use tracing_subscriber::{Layer, Registry};

/// zenoh's access-control module.
const ACL_TARGET: &str = "zenoh::net::routing::interceptor::access_control";
/// Refusals logged one by one; later ones are only counted.
const LOGGED_REFUSALS: u64 = 20;

/// What is shown unless `RUST_LOG` says otherwise: our info, zenoh's warnings, without the
/// warnings that only restate our configuration (no gossip, no scouting, no name checks).
pub const DEFAULT_FILTER: &str = "info,zenoh=warn,zenoh::net::routing::hat=error,\
zenoh::net::runtime::orchestrator=error,zenoh_link_tls=error";

/// Installs the subscriber: formatted lines on stderr, plus the refusal layer.
pub fn init() {
    let filter =
        EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(DEFAULT_FILTER));
    let acl = Targets::new().with_target(ACL_TARGET, LevelFilter::TRACE);
    Registry::default()
        .with(
            tracing_subscriber::fmt::layer()
                .with_writer(std::io::stderr)
                .with_filter(filter),
        )
        .with(Refusals::default().with_filter(acl))
        .init();
}

#[derive(Default)]
struct Refusals {
    seen: AtomicU64,
}

struct Message(String);

impl Visit for Message {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            self.0 = format!("{value:?}");
        }
    }
}

impl<S: tracing::Subscriber> Layer<S> for Refusals {
    fn on_event(&self, event: &tracing::Event<'_>, _ctx: Context<'_, S>) {
        let mut m = Message(String::new());
        event.record(&mut m);
        if !m.0.contains("is unauthorized to") {
            return;
        }
        let n = self.seen.fetch_add(1, Ordering::Relaxed) + 1;
        if n <= LOGGED_REFUSALS {
            tracing::warn!(target: "runtime::access_control", "refused by access control: {}", m.0);
        } else if n.is_power_of_two() {
            tracing::warn!(target: "runtime::access_control", "{n} messages refused by access control so far");
        }
    }
}
