//! The fabric: one [`Transport`] that sends each topic over the transport its placement picks.
//!
//! A process holds one fabric. Topics whose publisher and subscribers all live in this process
//! stay in-process; a topic with an end in another process of the host goes over
//! [`Iceoryx2`] — all of its subscribers, local ones included, so that every subscriber sees
//! one stream in one order. Actor code never sees which.

use std::collections::HashSet;
use std::sync::Arc;

use super::inproc::InProcess;
use super::shm::Iceoryx2;
use super::{InputMode, Receiver, Sender, TopicKey, Transport, TransportError, Wake};
use crate::message::{Blob, Message};

/// Routes topics between the in-process and the iceoryx2 transport.
#[derive(Clone)]
pub struct Fabric {
    local: InProcess,
    shm: Option<(Iceoryx2, Arc<HashSet<TopicKey>>)>,
}

impl Fabric {
    /// Every topic in-process.
    pub fn local(local: InProcess) -> Self {
        Self { local, shm: None }
    }

    /// The topics in `shared` over `shm`, the rest in-process.
    pub fn with_shm(local: InProcess, shm: Iceoryx2, shared: HashSet<TopicKey>) -> Self {
        Self {
            local,
            shm: Some((shm, Arc::new(shared))),
        }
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
        if self.shm.is_some() {
            "in-process + iceoryx2"
        } else {
            self.local.name()
        }
    }

    fn publisher<M: Message>(&self, key: &TopicKey) -> Result<Box<dyn Sender<M>>, TransportError> {
        match self.shm_for(key) {
            Some(shm) => shm.publisher(key),
            None => self.local.publisher(key),
        }
    }

    fn subscriber<M: Message>(
        &self,
        key: &TopicKey,
        mode: InputMode,
        wake: Option<Arc<dyn Wake>>,
    ) -> Result<Box<dyn Receiver<M>>, TransportError> {
        match self.shm_for(key) {
            Some(shm) => shm.subscriber(key, mode, wake),
            None => self.local.subscriber(key, mode, wake),
        }
    }

    fn blob_publisher(&self, key: &TopicKey) -> Result<Box<dyn Sender<Blob>>, TransportError> {
        match self.shm_for(key) {
            Some(shm) => shm.blob_publisher(key),
            None => self.local.blob_publisher(key),
        }
    }

    fn blob_subscriber(
        &self,
        key: &TopicKey,
        mode: InputMode,
        wake: Option<Arc<dyn Wake>>,
    ) -> Result<Box<dyn Receiver<Blob>>, TransportError> {
        match self.shm_for(key) {
            Some(shm) => shm.blob_subscriber(key, mode, wake),
            None => self.local.blob_subscriber(key, mode, wake),
        }
    }
}
