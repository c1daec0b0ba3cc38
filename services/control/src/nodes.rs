//! The seam between the API and the live network: the [`Nodes`] trait.
//!
//! The control API does not know how configs reach the nodes (zenoh in production, memory in
//! tests); it hands each accepted version to [`Nodes::apply`] and reports what came back, and it
//! reads the nodes' live state through [`Nodes::live`]. The trait is object-safe (a boxed
//! future instead of `async fn`) so the state holds an `Arc<dyn Nodes>` and the router is not
//! generic. The in-memory implementation the tests use, `FakeNodes`, lives with them
//! (`tests/common/fake_nodes.rs`), out of the library.

use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::time::Duration;

use serde::Serialize;
use utoipa::ToSchema;

use crate::config::Versioned;
use crate::validate::ValidConfig;

/// The future [`Nodes::apply`] returns.
pub type ApplyFuture<'a> = Pin<Box<dyn Future<Output = ApplyOutcome> + Send + 'a>>;

/// The live network, as the control API sees it. Node ids are 1-based everywhere.
pub trait Nodes: Send + Sync + 'static {
    /// Distributes `config` and resolves once every node that is live has acknowledged it
    /// (switched at a seq boundary and runs it), or when `timeout` has passed, whichever is
    /// first. Nodes that are known to be down when the call starts are not waited for (they
    /// fetch the current config when they come back, so the implementation must keep the
    /// latest `config` for late joiners); a node that goes down during the call is pending.
    ///
    /// Calls are serialized by the API (one version at a time, increasing) and may be
    /// abandoned only after they resolve, so an implementation may hold per-call state.
    fn apply(&self, config: Arc<Versioned<ValidConfig>>, timeout: Duration) -> ApplyFuture<'_>;

    /// The latest known state of every node, sorted by id (nodes never heard of are absent).
    /// Called from request handlers: it must return a snapshot at once, never block.
    fn live(&self) -> Vec<NodeLive>;
}

/// What became of one distributed version. Each list is sorted by id; every node is in exactly
/// one of them.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, ToSchema)]
pub struct ApplyOutcome {
    /// Nodes that acknowledged the version.
    pub applied: Vec<usize>,
    /// Live nodes that did not acknowledge within the timeout (the laggards).
    pub pending: Vec<usize>,
    /// Nodes that were down, so not waited for.
    pub not_live: Vec<usize>,
    /// Nodes this version revokes, not waited for (absent when none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub revoked: Vec<usize>,
}

impl ApplyOutcome {
    /// Moves the nodes `revoked` names (`node-<k>`) out of the other lists into
    /// [`revoked`](Self::revoked): a revoked node is not waited for, whatever it answers.
    pub fn set_revoked<'a>(&mut self, revoked: impl IntoIterator<Item = &'a String>) {
        let ids: Vec<usize> = revoked
            .into_iter()
            .filter_map(|r| r.strip_prefix("node-")?.parse().ok())
            .collect();
        for list in [&mut self.applied, &mut self.pending, &mut self.not_live] {
            list.retain(|id| !ids.contains(id));
        }
        self.revoked = ids;
        self.revoked.sort_unstable();
        self.revoked.dedup();
    }

    /// Every live node applied the version.
    pub fn is_complete(&self) -> bool {
        self.pending.is_empty()
    }
}

/// One node's live state, from its telemetry and liveliness.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct NodeLive {
    /// Node id, 1..=N.
    pub id: usize,
    /// Whether the node is up (its liveliness token is present).
    pub alive: bool,
    /// Its latest iteration (update sequence number).
    pub seq: u64,
    /// `||w_o - w_k||^2` when the node knows `w_o`.
    pub msd: Option<f64>,
    /// Totals since the node started.
    pub payload_bits_sent: u64,
    pub encoded_bytes_sent: u64,
    /// Every message payload byte it published: updates (keyframes included), telemetry and
    /// configuration acks, what a subscriber to `diffusion/**` receives of it.
    pub published_bytes: u64,
    /// `published_bytes / seq`: what the node costs the network per iteration, beside its
    /// payload bits (absent before its first iteration).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub published_bytes_per_iteration: Option<f64>,
    /// Update messages published (fewer than `seq` when the scheme batches its bits).
    pub updates_sent: u64,
    pub updates_received: u64,
    pub updates_dropped: u64,
    pub updates_rejected: u64,
    pub resyncs: u64,
    /// The neighbours (ids) its last combination left out, by the resilient combination
    /// (only ids of its own neighbours are shown; anything else is a problem).
    pub excluded: Vec<usize>,
    /// Neighbours it left out in all, summed over its iterations.
    pub exclusions: u64,
    /// The configuration version the node runs.
    pub config_version: u64,
    /// Seconds since the node was last heard of.
    pub last_seen_secs: f64,
    /// What the control service cannot trust in what this node reports (a configuration
    /// version it never issued, values that are not finite or beyond any estimate): empty
    /// when all is well (and then absent from the JSON).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub problems: Vec<String>,
    /// When its certificate expires, in seconds since the Unix epoch, as it reports it
    /// (absent on a plaintext network).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub certificate_expires_unix: Option<u64>,
}

impl NodeLive {
    /// A node that is up, at iteration 0, with nothing sent, running version 0.
    pub fn new(id: usize) -> Self {
        Self {
            id,
            alive: true,
            seq: 0,
            msd: None,
            payload_bits_sent: 0,
            encoded_bytes_sent: 0,
            published_bytes: 0,
            published_bytes_per_iteration: None,
            updates_sent: 0,
            updates_received: 0,
            updates_dropped: 0,
            updates_rejected: 0,
            resyncs: 0,
            excluded: Vec::new(),
            exclusions: 0,
            config_version: 0,
            last_seen_secs: 0.0,
            problems: Vec::new(),
            certificate_expires_unix: None,
        }
    }
}
