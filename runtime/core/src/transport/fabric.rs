//! The fabric: one [`Transport`] that sends each topic over the transport its placement picks.
//!
//! A process holds one fabric. Topics whose publisher and subscribers all live in this process
//! stay in-process; a topic with an end in another process of the host goes over
//! [`Iceoryx2`] — all of its subscribers on this host, local ones included, so that every
//! subscriber sees one stream in one order. A topic with subscribers on other hosts is also
//! published on [`Zenoh`], and those subscribers read it from there. Actor code never sees
//! which.

use std::collections::HashSet;
use std::sync::Arc;

use super::inproc::InProcess;
use super::shm::Iceoryx2;
use super::zenoh::Zenoh;
use super::{InputMode, Receiver, Sender, TopicKey, Transport, TransportError, Wake};
use crate::message::{Blob, Message};

/// Routes topics between the in-process and the iceoryx2 transport.
#[derive(Clone)]
pub struct Fabric {
    local: InProcess,
    shm: Option<(Iceoryx2, Arc<HashSet<TopicKey>>)>,
    zenoh: Option<Arc<ZenohRoutes>>,
}

/// Which topics this process sends to or reads from other hosts.
pub struct ZenohRoutes {
    /// The transport.
    pub zenoh: Zenoh,
    /// Topics published here that subscribers on other hosts read.
    pub export: HashSet<TopicKey>,
    /// Topics published on other hosts that inputs here read.
    pub import: HashSet<TopicKey>,
    /// Kept alive as long as the fabric (the node's presence on the network).
    pub keep: Option<Box<dyn std::any::Any + Send + Sync>>,
}

impl Fabric {
    /// Every topic in-process.
    pub fn local(local: InProcess) -> Self {
        Self {
            local,
            shm: None,
            zenoh: None,
        }
    }

    /// The topics in `shared` over `shm`, the rest in-process.
    pub fn with_shm(local: InProcess, shm: Iceoryx2, shared: HashSet<TopicKey>) -> Self {
        Self {
            local,
            shm: Some((shm, Arc::new(shared))),
            zenoh: None,
        }
    }

    /// The same fabric, also carrying `routes` over zenoh.
    pub fn with_zenoh(mut self, routes: ZenohRoutes) -> Self {
        self.zenoh = Some(Arc::new(routes));
        self
    }

    /// The zenoh transport, if this fabric has one.
    pub fn zenoh(&self) -> Option<&Zenoh> {
        self.zenoh.as_ref().map(|z| &z.zenoh)
    }

    fn export(&self, key: &TopicKey) -> Option<&Zenoh> {
        self.zenoh
            .as_ref()
            .filter(|z| z.export.contains(key))
            .map(|z| &z.zenoh)
    }

    fn import(&self, key: &TopicKey) -> Option<&Zenoh> {
        self.zenoh
            .as_ref()
            .filter(|z| z.import.contains(key))
            .map(|z| &z.zenoh)
    }

    /// The iceoryx2 transport, if this fabric has one.
    pub fn shm(&self) -> Option<&Iceoryx2> {
        self.shm.as_ref().map(|(s, _)| s)
    }

    fn shm_for(&self, key: &TopicKey) -> Option<&Iceoryx2> {
        match &self.shm {
            Some((shm, shared)) if shared.contains(key) => Some(shm),
            _ => None,
        }
    }
}

impl Transport for Fabric {
    fn name(&self) -> &'static str {
        match (self.shm.is_some(), self.zenoh.is_some()) {
            (true, true) => "in-process + iceoryx2 + zenoh",
            (true, false) => "in-process + iceoryx2",
            (false, true) => "in-process + zenoh",
            (false, false) => self.local.name(),
        }
    }

    fn publisher<M: Message>(&self, key: &TopicKey) -> Result<Box<dyn Sender<M>>, TransportError> {
        let here = match self.shm_for(key) {
            Some(shm) => shm.publisher(key)?,
            None => self.local.publisher(key)?,
        };
        match self.export(key) {
            Some(z) => Ok(Box::new(Tee(here, z.publisher(key)?))),
            None => Ok(here),
        }
    }

    fn subscriber<M: Message>(
        &self,
        key: &TopicKey,
        mode: InputMode,
        wake: Option<Arc<dyn Wake>>,
    ) -> Result<Box<dyn Receiver<M>>, TransportError> {
        if let Some(z) = self.import(key) {
            return z.subscriber(key, mode, wake);
        }
        match self.shm_for(key) {
            Some(shm) => shm.subscriber(key, mode, wake),
            None => self.local.subscriber(key, mode, wake),
        }
    }

    fn blob_publisher(&self, key: &TopicKey) -> Result<Box<dyn Sender<Blob>>, TransportError> {
        let here = match self.shm_for(key) {
            Some(shm) => shm.blob_publisher(key)?,
            None => self.local.blob_publisher(key)?,
        };
        match self.export(key) {
            Some(z) => Ok(Box::new(Tee(here, z.blob_publisher(key)?))),
            None => Ok(here),
        }
    }

    fn blob_subscriber(
        &self,
        key: &TopicKey,
        mode: InputMode,
        wake: Option<Arc<dyn Wake>>,
    ) -> Result<Box<dyn Receiver<Blob>>, TransportError> {
        if let Some(z) = self.import(key) {
            return z.blob_subscriber(key, mode, wake);
        }
        match self.shm_for(key) {
            Some(shm) => shm.blob_subscriber(key, mode, wake),
            None => self.local.blob_subscriber(key, mode, wake),
        }
    }
}

/// Publishes to this host (first) and to other hosts.
struct Tee<M>(Box<dyn Sender<M>>, Box<dyn Sender<M>>);

impl<M> Sender<M> for Tee<M> {
    fn send(&mut self, msg: &M) -> Result<(), TransportError> {
        let here = self.0.send(msg);
        let there = self.1.send(msg);
        here.and(there)
    }
}
