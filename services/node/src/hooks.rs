//! The seam through which a test harness reaches into a running node: fault injection (lose
//! updates, cut links, freeze a node) and inspection of its replicas between two steps.
//!
//! Why a trait and not the faults themselves: production nodes carry none of it. A node's
//! [`NodeSpec::hooks`](crate::NodeSpec::hooks) is `None` unless a harness gives one; the
//! implementations (the harness's `Faults` and `Inspector`, in `tests/`) live with the tests,
//! so the binaries link no fault tables, coins or inspection queues. A cargo feature would do
//! the same, but features unify across a workspace: `cargo test --workspace` would build the
//! node crate, and every crate above it, a second time with the feature on.
//!
//! Node indices are 0-based here, as in the core.

/// What a harness may do to a node. Every method has a default that changes nothing.
pub trait Hooks: Send + Sync + std::fmt::Debug + 'static {
    /// Whether update `seq` of `from` is lost on its way to `to` (decided at the receiver, so
    /// a lost update costs the receiver exactly what a lost packet would).
    fn drops(&self, from: usize, to: usize, seq: u64) -> bool {
        let _ = (from, to, seq);
        false
    }

    /// Whether the link between `a` and `b` is cut, both ways: no update and no resync
    /// crosses it.
    fn is_cut(&self, a: usize, b: usize) -> bool {
        let _ = (a, b);
        false
    }

    /// Whether node `k` is frozen (a hung process: its session and liveliness token stay, but
    /// it neither iterates nor takes anything in). The node looks between two iterations.
    fn is_frozen(&self, k: usize) -> bool {
        let _ = k;
        false
    }

    /// Between two steps of node `k`: if someone waits for an inspection of it, give them
    /// `inspect()` (called at most once; cheap when nobody asks).
    fn inspect(&self, k: usize, inspect: &dyn Fn() -> Inspection) {
        let _ = (k, inspect);
    }
}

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

/// A node at one instant, between two steps of its loop: what it holds of each neighbour, so
/// that a receiver's replica can be compared with its sender's snapshot at the same seq.
/// Nothing of this goes on the wire.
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
