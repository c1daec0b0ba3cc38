//! An in-memory network for the control service's tests: nodes that acknowledge at once,
//! never, or are down. It lives with the tests, not in the library, so that no production
//! build carries it.
//!
//! A fake that acknowledges instantly would hide the timeout path, so a version that some live
//! node never acknowledges resolves only after the full timeout, as the real one does.

use std::collections::BTreeSet;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use diffusion_control::{ApplyFuture, ApplyOutcome, NodeLive, Nodes, ValidConfig, Versioned};

/// `N` simulated nodes.
#[derive(Debug)]
pub struct FakeNodes {
    inner: Mutex<Inner>,
}

#[derive(Debug)]
struct Inner {
    live: Vec<NodeLive>,
    never_ack: BTreeSet<usize>,
    applied: Vec<Arc<Versioned<ValidConfig>>>,
}

impl FakeNodes {
    /// Nodes `1..=n`, all up, at version 0, acknowledging every version at once.
    pub fn new(n: usize) -> Self {
        Self {
            inner: Mutex::new(Inner {
                live: (1..=n).map(NodeLive::new).collect(),
                never_ack: BTreeSet::new(),
                applied: Vec::new(),
            }),
        }
    }

    /// Node `id` stays up but never acknowledges a version.
    pub fn never_ack(self, id: usize) -> Self {
        self.lock().never_ack.insert(id);
        self
    }

    /// Marks node `id` up or down.
    pub fn set_alive(&self, id: usize, alive: bool) {
        if let Some(node) = self.lock().live.iter_mut().find(|n| n.id == id) {
            node.alive = alive;
        }
    }

    /// Replaces node `state.id`'s telemetry.
    pub fn set_live(&self, state: NodeLive) {
        if let Some(node) = self.lock().live.iter_mut().find(|n| n.id == state.id) {
            *node = state;
        }
    }

    /// The version node `id` runs.
    pub fn version_of(&self, id: usize) -> Option<u64> {
        self.lock()
            .live
            .iter()
            .find(|n| n.id == id)
            .map(|n| n.config_version)
    }

    /// Every version handed to [`Nodes::apply`], in order.
    pub fn distributed(&self) -> Vec<Arc<Versioned<ValidConfig>>> {
        self.lock().applied.clone()
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        // A panicking test thread must not make every later call panic too.
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }
}

impl Nodes for FakeNodes {
    fn apply(&self, config: Arc<Versioned<ValidConfig>>, timeout: Duration) -> ApplyFuture<'_> {
        let mut outcome = ApplyOutcome::default();
        {
            let mut inner = self.lock();
            let Inner {
                live,
                never_ack,
                applied,
            } = &mut *inner;
            for node in live.iter_mut() {
                if !node.alive {
                    outcome.not_live.push(node.id);
                } else if never_ack.contains(&node.id) {
                    outcome.pending.push(node.id);
                } else {
                    node.config_version = config.version;
                    outcome.applied.push(node.id);
                }
            }
            applied.push(config);
        }
        Box::pin(async move {
            if !outcome.is_complete() {
                tokio::time::sleep(timeout).await;
            }
            outcome
        })
    }

    fn live(&self) -> Vec<NodeLive> {
        self.lock().live.clone()
    }
}
