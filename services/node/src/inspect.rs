//! In-process inspection of a running node, for tests and tools that run nodes as a library
//! (the harness in `tests/`): what it holds of each neighbour, so that a receiver's replica
//! can be compared with its sender's snapshot at the same seq (served by the sender's `state`
//! queryable). Nothing of this goes on the wire.
//!
//! A node given an [`Inspector`] answers requests between two steps of its loop (an atomic
//! load per step when nobody asks), so an answer is a consistent picture of the node at one
//! instant. A node that is not running never answers: bound the wait with a timeout.

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

use tokio::sync::oneshot;

/// What a node holds of one neighbour.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplicaState {
    /// 0-based index of the neighbour.
    pub neighbour: usize,
    /// Seq of the last update (or snapshot) applied to the replica (0: none yet).
    pub applied: u64,
    /// The replica waits for a resync: it is not meant to equal anything now.
    pub behind: bool,
    /// The neighbour counts in the combination (liveliness and, free-running, freshness).
    pub live: bool,
    pub replica: Vec<f64>,
}

/// A node at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct Inspection {
    /// 0-based.
    pub index: usize,
    /// Iterations done.
    pub iteration: u64,
    /// `(seq, replica)`: what its neighbours hold of it after its last update.
    pub own: (u64, Vec<f64>),
    pub replicas: Vec<ReplicaState>,
}

/// Requests of inspections of one node; give it to the node in
/// [`NodeSpec::inspector`](crate::NodeSpec::inspector).
#[derive(Debug, Default)]
pub struct Inspector {
    wanted: AtomicBool,
    waiting: Mutex<Vec<oneshot::Sender<Inspection>>>,
}

impl Inspector {
    /// Asks the node for an inspection; it answers after its current step.
    pub fn request(&self) -> oneshot::Receiver<Inspection> {
        let (tx, rx) = oneshot::channel();
        let mut waiting = self.waiting.lock().unwrap_or_else(|e| e.into_inner());
        waiting.push(tx);
        self.wanted.store(true, Ordering::Release);
        rx
    }

    /// Answers the pending requests, if any, with `inspect()`.
    pub(crate) fn serve(&self, inspect: impl FnOnce() -> Inspection) {
        if !self.wanted.swap(false, Ordering::AcqRel) {
            return;
        }
        let waiting = std::mem::take(&mut *self.waiting.lock().unwrap_or_else(|e| e.into_inner()));
        if waiting.is_empty() {
            return;
        }
        let inspection = inspect();
        for tx in waiting {
            let _ = tx.send(inspection.clone());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Inspection {
        Inspection {
            index: 2,
            iteration: 7,
            own: (7, vec![1.0]),
            replicas: Vec::new(),
        }
    }

    #[test]
    fn requests_are_answered_once_each_and_only_when_asked() {
        let inspector = Inspector::default();
        inspector.serve(|| panic!("nobody asked"));
        let (mut a, mut b) = (inspector.request(), inspector.request());
        inspector.serve(sample);
        assert_eq!(a.try_recv().ok(), Some(sample()));
        assert_eq!(b.try_recv().ok(), Some(sample()));
        inspector.serve(|| panic!("already answered"));
    }
}
