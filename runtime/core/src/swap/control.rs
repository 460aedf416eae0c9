//! The control service of a hot-swapping actor: how `runtime swap` and `runtime rollback`
//! reach a running policy on this host.
//!
//! An iceoryx2 `[u8]` service `rt/<topology>/@swap/<actor>`; the loader thread subscribes, the
//! command line publishes one request: `O` and a safetensors file (an offer), or `R` and a model
//! name (a rollback; empty: every model). The reply is the actor's status (`runtime status`):
//! its swap and refusal counts and the versions it runs.

use iceoryx2::prelude::*;

use crate::status::{Svc, shm_node};

/// Publishers (command lines) at once, at most.
const MAX_PUBLISHERS: usize = 4;

/// The service name of `actor`'s control in a run of `topology`.
pub fn key(topology: &str, actor: &str) -> String {
    format!("rt/{topology}/@swap/{actor}")
}

/// A request.
pub(crate) enum Control {
    Offer(Vec<u8>),
    Rollback(String),
}

/// The loader's end.
pub(crate) struct ControlListener {
    subscriber: iceoryx2::port::subscriber::Subscriber<Svc, [u8], ()>,
    _node: Node<Svc>,
}

fn service(
    node: &Node<Svc>,
    name: &str,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, [u8], ()>, String>
{
    let sn = ServiceName::new(name).map_err(|e| format!("{name}: {e:?}"))?;
    node.service_builder(&sn)
        .publish_subscribe::<[u8]>()
        .history_size(0)
        .subscriber_max_buffer_size(4)
        .max_publishers(MAX_PUBLISHERS)
        .max_subscribers(2)
        .max_nodes(MAX_PUBLISHERS + 2)
        .open_or_create()
        .map_err(|e| format!("service {name}: {e:?}"))
}

impl ControlListener {
    pub fn open(topology: &str, actor: &str) -> Result<Self, String> {
        let node = shm_node()?;
        let name = key(topology, actor);
        let subscriber = service(&node, &name)?
            .subscriber_builder()
            .create()
            .map_err(|e| format!("subscriber {name}: {e:?}"))?;
        Ok(Self {
            subscriber,
            _node: node,
        })
    }

    /// The next request, if any; malformed ones are logged and skipped.
    pub fn try_recv(&mut self) -> Option<Control> {
        loop {
            let sample = match self.subscriber.receive() {
                Ok(Some(s)) => s,
                Ok(None) => return None,
                Err(e) => {
                    tracing::warn!("control service: {e:?}");
                    return None;
                }
            };
            let bytes: &[u8] = sample.payload();
            match bytes.split_first() {
                Some((b'O', rest)) => return Some(Control::Offer(rest.to_vec())),
                Some((b'R', rest)) => match std::str::from_utf8(rest) {
                    Ok(model) => return Some(Control::Rollback(model.to_owned())),
                    Err(_) => tracing::warn!("control service: a rollback with a bad model name"),
                },
                _ => tracing::warn!("control service: an unknown request ignored"),
            }
        }
    }
}

/// The command line's end: sends one request to a running actor.
pub struct ControlSender {
    publisher: iceoryx2::port::publisher::Publisher<Svc, [u8], ()>,
    _node: Node<Svc>,
}

impl ControlSender {
    /// Connects to `actor` of the running `topology`; fails if it is not listening.
    pub fn connect(topology: &str, actor: &str, max_bytes: usize) -> Result<Self, String> {
        let node = shm_node()?;
        let name = key(topology, actor);
        let sn = ServiceName::new(&name).map_err(|e| format!("{name}: {e:?}"))?;
        let factory = node
            .service_builder(&sn)
            .publish_subscribe::<[u8]>()
            .open()
            .map_err(|e| {
                format!("no actor `{actor}` of a running `{topology}` takes weights on this host ({e:?})")
            })?;
        if factory.dynamic_config().number_of_subscribers() == 0 {
            return Err(format!(
                "actor `{actor}` of `{topology}` is not listening (the run has ended?)"
            ));
        }
        let publisher = factory
            .publisher_builder()
            .initial_max_slice_len(max_bytes.max(1))
            .create()
            .map_err(|e| format!("publisher {name}: {e:?}"))?;
        Ok(Self {
            publisher,
            _node: node,
        })
    }

    fn send(&mut self, tag: u8, body: &[u8]) -> Result<(), String> {
        let sample = self
            .publisher
            .loan_slice_uninit(body.len() + 1)
            .map_err(|e| format!("{e:?}"))?;
        let sample = sample.write_from_fn(|i| if i == 0 { tag } else { body[i - 1] });
        sample.send().map(|_| ()).map_err(|e| format!("{e:?}"))
    }

    /// Offers a safetensors file.
    pub fn offer(&mut self, bytes: &[u8]) -> Result<(), String> {
        self.send(b'O', bytes)
    }

    /// Asks for a rollback of `model` (empty: every model).
    pub fn rollback(&mut self, model: &str) -> Result<(), String> {
        self.send(b'R', model.as_bytes())
    }
}
