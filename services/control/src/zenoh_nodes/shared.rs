//! The state the zenoh callbacks share with [`ZenohNodes`](super::ZenohNodes): the per-node
//! records behind one short mutex, the change counter, and the current version.

use std::sync::{Arc, Mutex, MutexGuard, RwLock};

use diffusion_proto::Keys;
use tokio::sync::watch;
use zenoh::bytes::ZBytes;

use super::seen::Seen;
use crate::config::Versioned;
use crate::validate::ValidConfig;

/// The current version and its encoding.
pub(super) struct Current {
    pub(super) config: Arc<Versioned<ValidConfig>>,
    pub(super) bytes: ZBytes,
}

/// State shared with the zenoh callbacks.
pub(super) struct Shared {
    pub(super) keys: Keys,
    pub(super) nodes: Mutex<Vec<Seen>>,
    /// Bumped whenever liveliness or an acknowledgement changes.
    pub(super) changed: watch::Sender<u64>,
    pub(super) current: RwLock<Current>,
}

impl Shared {
    pub(super) fn lock(&self) -> MutexGuard<'_, Vec<Seen>> {
        self.nodes.lock().unwrap_or_else(|e| e.into_inner())
    }

    pub(super) fn bump(&self) {
        self.changed.send_modify(|g| *g = g.wrapping_add(1));
    }

    pub(super) fn current(&self) -> (Arc<Versioned<ValidConfig>>, ZBytes) {
        let c = self.current.read().unwrap_or_else(|e| e.into_inner());
        (Arc::clone(&c.config), c.bytes.clone())
    }

    /// The newest version this service issued (its current one).
    pub(super) fn issued(&self) -> u64 {
        self.current
            .read()
            .unwrap_or_else(|e| e.into_inner())
            .config
            .version
    }

    pub(super) fn set_current(&self, config: Arc<Versioned<ValidConfig>>, bytes: ZBytes) {
        *self.current.write().unwrap_or_else(|e| e.into_inner()) = Current { config, bytes };
    }

    /// The 0-based index of a node id from a key, if it is one of ours.
    pub(super) fn index(&self, id: Option<usize>, n: usize) -> Option<usize> {
        id.filter(|k| (1..=n).contains(k)).map(|k| k - 1)
    }
}
