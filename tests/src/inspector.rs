//! In-process inspection of a running node: what it holds of each neighbour
//! ([`Inspection`]), so that a receiver's replica can be compared with its sender's snapshot at
//! the same seq (served by the sender's `state` queryable). Nothing of this goes on the wire.
//!
//! A node whose [`Hooks`](diffusion_node::Hooks) answer with an [`Inspector`] answers requests
//! between two steps of its loop (an atomic load per step when nobody asks), so an answer is a
//! consistent picture of the node at one instant. A node that is not running never answers:
//! bound the wait with a timeout.

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

use diffusion_node::Inspection;
use tokio::sync::oneshot;

/// Requests of inspections of one node (the harness gives each node its own, in its
/// [`Hooks`](diffusion_node::Hooks)).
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
    pub fn serve(&self, inspect: &dyn Fn() -> Inspection) {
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
        inspector.serve(&|| panic!("nobody asked"));
        let (mut a, mut b) = (inspector.request(), inspector.request());
        inspector.serve(&sample);
        assert_eq!(a.try_recv().ok(), Some(sample()));
        assert_eq!(b.try_recv().ok(), Some(sample()));
        inspector.serve(&|| panic!("already answered"));
    }
}
