//! # diffusion-harness
//!
//! A whole diffusion-net network in one process, for tests and for anyone who wants to watch
//! what loss, crashes and partitions do: [`Harness::start`] runs `N` nodes
//! ([`diffusion_node::run_node`]) in tokio tasks, **each on its own zenoh session** listening
//! on its own loopback TCP port, plus one observer session that follows every node's
//! telemetry. Then:
//!
//! - [`Harness::faults`]: drop a fraction of the updates on a link or on all links, cut and
//!   heal links (the nodes consult it on every update they receive and every resync they ask
//!   for; see [`Faults`]);
//! - [`Harness::kill`] / [`Harness::restart`]: stop a node and close its session (its
//!   neighbours see its liveliness token go and renormalize), then start it again from scratch
//!   on the same endpoint (its neighbours `rejoin` it, it resyncs their replicas);
//! - [`Harness::latest`], [`Harness::network_msd_db`], [`Harness::mean_msd`]: what the
//!   telemetry says; [`Harness::wait_until`] to wait for a condition on it;
//! - [`Harness::check_replicas`]: compares what a node holds of each neighbour with that
//!   neighbour's own snapshot at the same seq, served by its `state` queryable;
//! - [`Harness::api`]: with [`HarnessConfig::control`] set, the control service runs on the
//!   observer's session ([`diffusion_control::zenoh_state`], declared before any node starts)
//!   and its REST router answers requests in-process (`tower`'s `oneshot`, the whole axum
//!   stack: extractors, layers, errors);
//! - [`Harness::stop`]: every node's [`NodeReport`].
//!
//! Why it is built this way:
//!
//! - **One session per node, real TCP.** The nodes exchange serialized protobuf over zenoh
//!   links exactly as separate processes would; only the process is shared. Fault injection
//!   is receiver-side (the shared [`Faults`]), so a dropped update costs the receiver exactly
//!   what a lost packet would: a gap, then a resync.
//! - **Explicit links, no scouting.** Multicast scouting is off (tests run in parallel on one
//!   machine and must not find each other) and so is gossip, so the links are exactly the ones
//!   configured. Since zenoh 1.9 peers do not relay for each other, so every pair of nodes that
//!   exchange messages must be linked directly. [`LinkPlan::Clique`] links every pair (what a
//!   deployment found by gossip looks like); [`LinkPlan::Neighbours`] links only graph
//!   neighbours, which is exactly what the nodes need (a node talks only to its neighbours:
//!   updates, `state` queries, liveliness, their telemetry) and keeps a 100-node network at
//!   ~500 TCP links instead of 4950. Node `k` connects to the observer and to the linked
//!   nodes started before it; a restarted node connects to all of them. [`LinkPlan::Shared`]
//!   puts every node on the observer's session instead, as `diffusion run` does: zenoh
//!   delivers between them in-process (no TCP), for the scale benchmarks; a killed node's
//!   declarations go with it, the session stays.
//! - **Sessions open without waiting.** By default `zenoh::open` waits up to the scouting
//!   delay (500 ms) for its connections and their first declarations; opening 100 sessions
//!   one after the other would take most of a minute. The harness turns that off
//!   (`open/return_conditions/connect_scouted = false`) and waits for what it needs instead:
//!   every node waits for its neighbours' liveliness tokens before it starts iterating, and
//!   [`Harness::start`] returns once the observer sees every node's token.
//! - **The observer listens first** and every node connects to it, so a restarted node is
//!   followed again without the observer having to reconnect.
//! - **Telemetry goes into shared state from a callback** (latest message per node and a
//!   bounded history of `(seq, msd)`), never into a queue someone must drain: a test that
//!   stops reading cannot stall zenoh.
//! - **Free ports with retry.** A port is found by binding port 0, released, and handed to
//!   zenoh; when another test took it in between, opening is retried on a new one (a restart
//!   retries the same endpoint a few times instead: its neighbours know it by that address).
//! - **Everything that can block is bounded**: `Session::close` can take ~10 s under loss
//!   (docs/contract.md, "Zenoh behaviour the code relies on"), a node that does not stop when cancelled is aborted.
//!
//! Where things are: `lifecycle` (start, kill, restart, stop), `sessions` (the zenoh
//! sessions and their configurations), `observer` (what the telemetry says, waits),
//! `replicas` (inspections against the senders' snapshots), `control` (the control service
//! and its API), `faults` and `inspector` (the [`Hooks`](diffusion_node::Hooks) the nodes are
//! given), `config`, `measure` (the simulator's reference, dB), `wire` (what an
//! outside subscriber counts of each node's messages).
//!
//! Node indices are 0-based in this API (like [`Faults`] and [`NodeReport::index`]); the
//! telemetry's `sender` and the key expressions are 1-based.
//!
//! ```no_run
//! # async fn demo() -> Result<(), diffusion_harness::HarnessError> {
//! use std::sync::Arc;
//! use std::time::Duration;
//! use diffusion_estimator::Scenario;
//! use diffusion_harness::{Harness, HarnessConfig, scheme_index};
//!
//! let scenario = Arc::new(Scenario::paper_fig3());
//! let full = scheme_index(&scenario, "full").expect("paper-fig3 has full diffusion");
//! let harness = Harness::start(HarnessConfig::new("demo", scenario, full, 1)).await?;
//! harness.faults().set_drop_all(0.1);
//! harness
//!     .wait_until(|h| h.network_msd_db().is_some_and(|db| db < -15.0), Duration::from_secs(10))
//!     .await?;
//! let reports = harness.stop().await?;
//! # Ok(()) }
//! ```
//! (Use a multi-thread tokio runtime: zenoh panics on the current-thread one.)

use std::sync::{Arc, Mutex};
use std::time::Duration;

use diffusion_node::{Keys, NodeError, NodeReport, loopback};
use thiserror::Error;
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;
use zenoh::Session;
use zenoh::pubsub::Subscriber;

pub use axum::http::{Method, StatusCode};
pub use diffusion_control::ApiOptions;
pub use diffusion_security::Identity;

mod config;
mod control;
mod faults;
mod flood;
mod inspector;
mod lifecycle;
mod measure;
mod observer;
mod replicas;
mod routers;
mod sessions;
pub mod wire;

pub use config::{HARNESS_TELEMETRY_HZ, HarnessConfig, LinkPlan};
pub use control::ApiResponse;
pub use faults::Faults;
pub use flood::{ConnectionFlood, FloodStats};
pub use inspector::Inspector;
pub use measure::{db, one_at_a_time, rss_bytes, scheme_index, simulated_mean_msd};
pub use replicas::ReplicaCheck;
pub use routers::router_names;
pub use sessions::open_secured;

use control::Control;
use observer::Observed;

/// Between two polls of [`Harness::wait_until`].
const POLL: Duration = Duration::from_millis(10);

/// What can go wrong in the harness.
#[derive(Debug, Error)]
pub enum HarnessError {
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error(transparent)]
    Loopback(#[from] loopback::LoopbackError),
    #[error("could not open a session on {endpoint} after {attempts} attempts: {reason}")]
    Open {
        endpoint: String,
        attempts: usize,
        reason: String,
    },
    #[error("scenario has {nodes} nodes, there is no node index {index}")]
    NoSuchNode { index: usize, nodes: usize },
    #[error("scenario has {schemes} schemes, there is no scheme index {index}")]
    NoSuchScheme { index: usize, schemes: usize },
    #[error("node {index} is {state}")]
    WrongState { index: usize, state: &'static str },
    #[error("node {index} failed: {source}")]
    Node {
        index: usize,
        #[source]
        source: NodeError,
    },
    #[error("node {index}'s task panicked or was aborted: {reason}")]
    Task { index: usize, reason: String },
    #[error("node {index} did not stop within {waited:?} of being cancelled (aborted)")]
    StopTimeout { index: usize, waited: Duration },
    #[error("the observer did not see nodes {missing:?} come alive within {waited:?}")]
    Startup {
        missing: Vec<usize>,
        waited: Duration,
    },
    #[error("condition not met within {0:?}")]
    Timeout(Duration),
    #[error("node {index} did not answer an inspection within {waited:?}")]
    Inspect { index: usize, waited: Duration },
    #[error("control service: {0}")]
    Control(String),
}

fn zenoh_err(e: impl std::fmt::Display) -> HarnessError {
    HarnessError::Zenoh(e.to_string())
}

/// A running node.
struct Running {
    session: Session,
    token: CancellationToken,
    task: JoinHandle<Result<NodeReport, NodeError>>,
}

struct Slot {
    endpoint: String,
    inspector: Arc<Inspector>,
    running: Option<Running>,
}

/// `N` nodes in-process, each on its own zenoh session, and an observer. See the crate docs.
pub struct Harness {
    config: HarnessConfig,
    keys: Keys,
    root: CancellationToken,
    observer: Option<Session>,
    /// What the nodes connect to: the observer (a peer mesh), or the first router (secured).
    observer_endpoint: String,
    /// Secured: the routers, and the control service's own session.
    routers: Option<routers::Routers>,
    control_session: Option<Session>,
    observed: Arc<Mutex<Observed>>,
    _subscribers: Vec<Subscriber<()>>,
    slots: Vec<Slot>,
    control: Option<Control>,
}

impl Drop for Harness {
    /// A harness dropped without [`stop`](Harness::stop) (a failed test) cancels its nodes.
    fn drop(&mut self) {
        self.root.cancel();
    }
}
