//! The zenoh implementation of [`Nodes`]: [`ZenohNodes`], and [`serve_zenoh`], the whole
//! control service on one zenoh session.
//!
//! ## What it declares (keys of [`Keys`], docs/contract.md)
//!
//! | key | declaration | carries |
//! |---|---|---|
//! | `diffusion/<net>/alive/*` | liveliness subscriber, with history | which nodes are up |
//! | `diffusion/<net>/node/*/telemetry` | subscriber | `Telemetry`: the latest per node, for [`Nodes::live`] |
//! | `diffusion/<net>/node/*/ack` | subscriber | `ConfigAck`: which version each node runs |
//! | `diffusion/<net>/config` | publisher | `NetworkConfig`: each new version, republished until acknowledged |
//! | `diffusion/<net>/config` | queryable | `NetworkConfig`: the current version, for late joiners and restarts |
//!
//! ## The acknowledgement protocol (what a node must do)
//!
//! 1. At start, and whenever it restarts, a node queries `diffusion/<net>/config` (a `get`).
//!    The queryable answers with one reply on that key: the current version encoded as
//!    `NetworkConfig` (`version`, `nodes`, `scheme`, `mu`, `sigma`, `projection_std`, the
//!    weights on the graph's links only as `self_weights`, `link_weights` and `symmetric`,
//!    `telemetry_hz`, `resilience`; see [`to_proto`]). It always answers, version 0 included.
//! 2. It subscribes to `diffusion/<net>/config`. Every new version is published there, and
//!    **republished every [`REPUBLISH_PERIOD`] until every live node acknowledged it** (or the
//!    apply timeout), so a node must treat a `NetworkConfig` whose `version` is not newer than
//!    the one it runs as a no-op (no switch, no reset) — but acknowledging it again is allowed
//!    and harmless.
//! 3. It switches to a newer version at its next iteration boundary and then puts a `ConfigAck
//!    { node: k, version, seq }` on `diffusion/<net>/node/<k>/ack` (`node` must equal the `k` of
//!    the key, or the ack is ignored; `seq` is the first iteration run under `version`).
//!    Versions only grow: an ack says "I run `version` or newer".
//! 4. Its `Telemetry.config_version` on `node/<k>/telemetry` counts as an acknowledgement of
//!    that version too (redundancy: a lost ack is covered by the next telemetry).
//!
//! 5. **Reconciliation:** a live node whose latest ack or telemetry names an older version
//!    than the current one is sent the current version again, every [`REPUBLISH_PERIOD`] at
//!    first and backing off to [`RECONCILE_MAX_PERIOD`] while some node stays behind. So a node
//!    that missed its fetch at start (its links were not up yet), restarted, or hung through
//!    an apply catches up without a new change.
//!
//! A version `v` counts as applied by node `k` once any ack (or telemetry) from `k` names a
//! version `>= v`. [`Nodes::apply`] resolves once every node that was live when it started, or
//! became live during it, applied `v`; nodes that were down throughout are `not_live`.
//!
//! ## Callbacks never block
//!
//! Every zenoh callback here takes one short `std::sync::Mutex` (never held across an await),
//! updates the per-node record and bumps a `tokio::sync::watch` counter (which never blocks
//! and keeps no queue). The queryable feeds a [`RingChannel`] of [`QUERY_QUEUE`] queries
//! drained by one task; when it is full the oldest query is dropped (its querier times out and
//! asks again).
//!
//! Liveliness history arrives asynchronously: right after [`ZenohNodes::new`] the nodes that
//! are already up may not be known yet (a few milliseconds on a LAN).
//!
//! [`Nodes`]: crate::nodes::Nodes
//! [`Nodes::live`]: crate::nodes::Nodes::live
//! [`Nodes::apply`]: crate::nodes::Nodes::apply
//! [`RingChannel`]: zenoh::handlers::RingChannel

use std::sync::Arc;
use std::time::Duration;

use diffusion_proto::Keys;
use tokio::task::JoinHandle;
use zenoh::pubsub::{Publisher, Subscriber};

use crate::config::Versioned;
use crate::validate::ValidConfig;

mod adopt;
mod callbacks;
mod declare;
mod distribute;
mod live;
mod seen;
mod service;
mod shared;
mod wire;

pub use adopt::adopt_running;
pub use declare::ZenohNodesError;
pub use service::{ServeError, serve_zenoh, zenoh_state};
pub use wire::to_proto;

/// The wire form of a scheme (`reduced-dim` carries its rank `r`).
pub use diffusion_proto::scheme_to_proto;

use shared::Shared;

/// How often [`Nodes::apply`](crate::nodes::Nodes::apply) republishes a version until every
/// live node acknowledged it.
pub const REPUBLISH_PERIOD: Duration = Duration::from_millis(200);

/// The longest period between two reconciliation publications (module docs, item 5).
pub const RECONCILE_MAX_PERIOD: Duration = Duration::from_secs(5);

/// Queries on `config` buffered for the answering task; beyond that the oldest is dropped.
pub const QUERY_QUEUE: usize = 64;

/// Largest `ConfigAck` or `Telemetry` accepted, in bytes (bigger ones are ignored).
pub const MAX_NODE_MESSAGE_BYTES: usize = diffusion_proto::MAX_MESSAGE_BYTES;

/// The live network of `N` nodes on one zenoh session (see the module docs).
///
/// Dropping it undeclares everything.
pub struct ZenohNodes {
    shared: Arc<Shared>,
    publisher: Arc<Publisher<'static>>,
    queryable: JoinHandle<()>,
    reconcile: JoinHandle<()>,
    _subscribers: Vec<Subscriber<()>>,
}

impl std::fmt::Debug for ZenohNodes {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ZenohNodes")
            .field("prefix", &self.shared.keys.prefix())
            .field("nodes", &self.shared.lock().len())
            .field("version", &self.current().version)
            .finish_non_exhaustive()
    }
}

impl ZenohNodes {
    /// The version the queryable serves (the latest one handed to
    /// [`Nodes::apply`](crate::nodes::Nodes::apply)).
    pub fn current(&self) -> Arc<Versioned<ValidConfig>> {
        self.shared.current().0
    }

    /// The highest version node `id` (1-based) acknowledged, if any.
    pub fn acked(&self, id: usize) -> Option<u64> {
        self.shared
            .lock()
            .get(id.checked_sub(1)?)
            .and_then(|s| s.acked)
    }

    /// The key expressions in use.
    pub fn keys(&self) -> &Keys {
        &self.shared.keys
    }
}

#[cfg(test)]
mod tests;
