//! The trace digest: one hash over every message a deterministic run published, in order.
//!
//! Two runs of the same topology with the same seed must print the same digest; any change in
//! what was published, when (the header's stamp), by whom or in which order changes it.

use std::sync::{Mutex, PoisonError};

use crate::transport::{Tap, TopicKey};

/// A [`Tap`] that hashes every publication.
pub struct TraceDigest {
    state: Mutex<(blake3::Hasher, u64)>,
}

impl Default for TraceDigest {
    fn default() -> Self {
        Self {
            state: Mutex::new((blake3::Hasher::new(), 0)),
        }
    }
}

impl TraceDigest {
    /// A digest of nothing yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// The digest so far, as lowercase hex.
    pub fn hex(&self) -> String {
        let state = self.state.lock().unwrap_or_else(PoisonError::into_inner);
        state.0.finalize().to_hex().to_string()
    }

    /// Messages hashed so far.
    pub fn messages(&self) -> u64 {
        self.state.lock().unwrap_or_else(PoisonError::into_inner).1
    }
}

impl Tap for TraceDigest {
    fn published(&self, key: &TopicKey, type_name: &'static str, bytes: &[u8]) {
        let mut state = self.state.lock().unwrap_or_else(PoisonError::into_inner);
        let (hasher, count) = &mut *state;
        for part in [
            key.actor.as_bytes(),
            key.port.as_bytes(),
            type_name.as_bytes(),
        ] {
            hasher.update(&(part.len() as u64).to_le_bytes());
            hasher.update(part);
        }
        hasher.update(&(bytes.len() as u64).to_le_bytes());
        hasher.update(bytes);
        *count += 1;
    }
}
