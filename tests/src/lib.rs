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

use std::collections::VecDeque;
use std::ops::RangeInclusive;
use std::path::Path;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use axum::body::Body;
use axum::http::Request;
use diffusion_control::{ControlState, ZenohNodes};
use diffusion_estimator::Scenario;
use diffusion_node::{
    Faults, Inspection, Inspector, Keys, Mode, NodeError, NodeReport, NodeSpec, loopback, run_node,
};
use diffusion_proto::{Snapshot, pb};
pub use diffusion_security::Identity;
use prost::Message;
use thiserror::Error;
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;
use tower::ServiceExt;
use zenoh::Session;
use zenoh::pubsub::Subscriber;
use zenoh::sample::SampleKind;

pub use axum::http::{Method, StatusCode};
pub use diffusion_control::ApiOptions;

pub mod wire;

/// The harness's telemetry rate: faster than a deployment's default (2 Hz), so that tests
/// that wait for a node's next report wait 50 ms, not 500.
pub const HARNESS_TELEMETRY_HZ: f64 = 20.0;

/// How many times a restarted node tries its old endpoint (the old listener may linger).
const REOPEN_ATTEMPTS: usize = 20;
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

/// Which nodes get a direct zenoh link (every node is linked to the observer).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LinkPlan {
    /// Every pair of nodes.
    #[default]
    Clique,
    /// Graph neighbours only: all a node needs, since it exchanges only with them.
    Neighbours,
    /// No links: every node runs on the observer's session (one process's nodes sharing what
    /// zenoh lets them share; an outside client connected to the observer still sees every
    /// message). Not with [`HarnessConfig::security`], where every node is its own identity.
    Shared,
}

/// How to run the network. [`HarnessConfig::new`] gives the defaults; the fields mirror
/// [`NodeSpec`]'s and apply to every node.
#[derive(Debug, Clone)]
pub struct HarnessConfig {
    /// Key-expression prefix `diffusion/<network>/`.
    pub network: String,
    pub scenario: Arc<Scenario>,
    /// Index of the scheme in the scenario (see [`scheme_index`]).
    pub scheme: usize,
    pub seed: u64,
    pub mode: Mode,
    /// Each node stops after this many iterations (`None`: when stopped).
    pub iterations: Option<u64>,
    pub keyframe_every: u64,
    /// Telemetry reports per second per node (version 0's rate; the control service, when
    /// there is one, starts with it too).
    pub telemetry_hz: f64,
    pub round_timeout: Duration,
    /// How long a node waits for its neighbours, and the harness for every node, at start.
    pub startup_timeout: Duration,
    pub stale_after: Duration,
    pub links: LinkPlan,
    /// `(seq, msd)` telemetry samples kept per node (the oldest go first).
    pub history: usize,
    /// Bound on closing one session, and on a cancelled node's stopping.
    pub close_timeout: Duration,
    /// The faults every node consults, so that a run can be faulty from its first update
    /// (also reachable as [`Harness::faults`]).
    pub faults: Arc<Faults>,
    /// Run the control service with these options (`None`: no control service).
    pub control: Option<ApiOptions>,
    /// Transport security: the directory `diffusion certs` (or
    /// [`diffusion_security::generate`]) filled. Then the links are not a peer mesh but what a
    /// secured deployment runs: one in-process zenoh router (TLS only, mutual TLS, the ACL of
    /// the network), and every node, the observer (identity `observer`) and the control
    /// service (identity `control`, on its own session) its clients, each with its identity's
    /// certificate. `links` is ignored then.
    pub security: Option<std::path::PathBuf>,
    /// Red-team runs: the nodes the scenario's `[attack]` names run it (off by default).
    pub red_team: bool,
}

impl HarnessConfig {
    /// Free-running at 1000 Hz (unlimited), keyframes every 100 updates, telemetry at
    /// [`HARNESS_TELEMETRY_HZ`] (each report with the MSD of every iteration since the one
    /// before), a clique, the MSD of 8192 iterations kept per node.
    pub fn new(
        network: impl Into<String>,
        scenario: Arc<Scenario>,
        scheme: usize,
        seed: u64,
    ) -> Self {
        Self {
            network: network.into(),
            scenario,
            scheme,
            seed,
            mode: Mode::FreeRunning {
                rate_hz: Some(1000.0),
            },
            iterations: None,
            keyframe_every: 100,
            telemetry_hz: HARNESS_TELEMETRY_HZ,
            round_timeout: Duration::from_secs(2),
            startup_timeout: Duration::from_secs(20),
            stale_after: Duration::from_secs(2),
            links: LinkPlan::Clique,
            history: 8192,
            close_timeout: Duration::from_secs(5),
            faults: Arc::new(Faults::default()),
            control: None,
            security: None,
            red_team: false,
        }
    }
}

/// The index of the scheme labelled `label` (e.g. `full`, `reduced-dim-r1`).
pub fn scheme_index(scenario: &Scenario, label: &str) -> Option<usize> {
    scenario.schemes.iter().position(|s| s.label == label)
}

/// `10 log10(x)`.
pub fn db(x: f64) -> f64 {
    10.0 * x.log10()
}

/// The simulator's reference for a networked run: the network MSD (linear) of scheme
/// `scheme` averaged over `trials` Monte-Carlo trials with seeds `first_seed..` and over the
/// iterations in `window`. A networked node with seed `S` draws the same observations and
/// projections as the simulator's trial with seed `S` (common random numbers), so with the
/// same seeds only the networking differs.
pub fn simulated_mean_msd(
    scenario: &Scenario,
    scheme: usize,
    first_seed: u64,
    trials: u64,
    window: RangeInclusive<u64>,
) -> Result<f64, HarnessError> {
    let spec = scenario
        .schemes
        .get(scheme)
        .ok_or(HarnessError::NoSuchScheme {
            index: scheme,
            schemes: scenario.schemes.len(),
        })?;
    let mut s = scenario.clone();
    s.schemes = vec![spec.clone()];
    s.iterations = *window.end();
    s.trials = trials.max(1);
    s.seed = first_seed;
    let out = diffusion_estimator::sim::simulate(&s, &|_| {});
    let from = window.start().saturating_sub(1) as usize;
    let curve = out.msd.first().map_or(&[][..], |c| &c[from.min(c.len())..]);
    Ok(curve.iter().sum::<f64>() / curve.len().max(1) as f64)
}

/// Serializes the paced networks of one test binary (the tests of a binary run in parallel
/// threads, and two 7-node networks at 2000 Hz on a small machine would slow each other):
/// hold the guard for the duration of a run.
pub async fn one_at_a_time() -> tokio::sync::MutexGuard<'static, ()> {
    static LOCK: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());
    LOCK.lock().await
}

/// Resident memory of this process in bytes (`VmRSS` of `/proc/self/status`; `None` where
/// there is no procfs).
pub fn rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// What the observer knows of one node.
#[derive(Debug, Clone, Default)]
struct View {
    latest: Option<pb::Telemetry>,
    /// `(seq, msd)` of the current incarnation, oldest first, bounded.
    history: VecDeque<(u64, f64)>,
    /// Its liveliness token is present.
    alive: bool,
    /// Reports received from it, every incarnation.
    received: u64,
}

#[derive(Debug)]
struct Observed {
    views: Vec<View>,
    capacity: usize,
}

impl Observed {
    fn telemetry(&mut self, t: pb::Telemetry) {
        let Some(view) = (t.sender as usize)
            .checked_sub(1)
            .and_then(|i| self.views.get_mut(i))
        else {
            return;
        };
        view.received += 1;
        // a seq going back means the node restarted: its history starts again
        if view.latest.as_ref().is_some_and(|l| t.seq < l.seq) {
            view.history.clear();
        }
        // every iteration since the previous report (a trace that does not check is a lie:
        // the report's own (seq, msd) still counts)
        let series = diffusion_proto::telemetry::msd_series(&t)
            .unwrap_or_else(|_| t.msd.map(|m| vec![(t.seq, m)]).unwrap_or_default());
        for point in series {
            if view.history.back().is_some_and(|&(s, _)| point.0 <= s) {
                continue;
            }
            if view.history.len() >= self.capacity {
                view.history.pop_front();
            }
            view.history.push_back(point);
        }
        view.latest = Some(t);
    }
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

/// How a node's replicas compare with their senders' snapshots ([`Harness::check_replicas`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReplicaCheck {
    /// 0-based.
    pub node: usize,
    /// Its iteration when inspected.
    pub iteration: u64,
    /// Replicas compared with the sender's snapshot at the same seq, and found equal.
    pub equal: usize,
    /// Replicas that differ from the sender's snapshot at the same seq: `(neighbour, seq)`.
    /// A replica that is not waiting for a resync must never differ.
    pub mismatches: Vec<(usize, u64)>,
    /// Replicas waiting for a resync (not comparable now).
    pub behind: Vec<usize>,
    /// Neighbours not counted in the combination (gone or silent).
    pub not_live: Vec<usize>,
    /// Replicas whose sender did not serve the snapshot at their seq (none applied yet, or
    /// too old for its history of snapshots, or it is unreachable).
    pub unavailable: Vec<usize>,
}

impl ReplicaCheck {
    /// Every replica was compared and equals its sender's snapshot.
    pub fn agrees(&self) -> bool {
        self.mismatches.is_empty()
            && self.behind.is_empty()
            && self.not_live.is_empty()
            && self.unavailable.is_empty()
    }
}

/// `N` nodes in-process, each on its own zenoh session, and an observer. See the crate docs.
pub struct Harness {
    config: HarnessConfig,
    keys: Keys,
    root: CancellationToken,
    observer: Option<Session>,
    /// What the nodes connect to: the observer (a peer mesh), or the router (secured).
    observer_endpoint: String,
    /// Secured: the router's session, and the control service's own.
    router: Option<Session>,
    control_session: Option<Session>,
    observed: Arc<Mutex<Observed>>,
    _subscribers: Vec<Subscriber<()>>,
    slots: Vec<Slot>,
    control: Option<Control>,
}

/// The control service of a harness.
struct Control {
    state: ControlState,
    nodes: Arc<ZenohNodes>,
    router: axum::Router,
}

/// An answer of the control API: status, `ETag` and the JSON body (`Null` when not JSON).
#[derive(Debug, Clone)]
pub struct ApiResponse {
    pub status: StatusCode,
    pub etag: Option<String>,
    pub body: serde_json::Value,
    /// The body as text (for `/metrics`).
    pub text: String,
}

impl Drop for Harness {
    /// A harness dropped without [`stop`](Harness::stop) (a failed test) cancels its nodes.
    fn drop(&mut self) {
        self.root.cancel();
    }
}

/// The harness's peers: the loopback peer without gossip, and `open` returns without waiting
/// for scouted peers (the harness waits for liveliness instead).
fn session_config(listen: &str, connect: &[String]) -> Result<zenoh::Config, HarnessError> {
    let mut config = loopback::peer_config(&[listen.to_string()], connect)?;
    loopback::set(&mut config, "scouting/gossip/enabled", "false".into())?;
    loopback::set(
        &mut config,
        "open/return_conditions/connect_scouted",
        "false".into(),
    )?;
    Ok(config)
}

/// A session listening on a fresh loopback port: `(session, endpoint)`.
async fn open_fresh(connect: &[String]) -> Result<(Session, String), HarnessError> {
    loopback::open_on_free_port("tcp", |endpoint| session_config(endpoint, connect)).await
}

/// The zenoh configuration of `who` in a secured harness: `listen` (the router) or `connect`
/// (a client), exactly as the services apply it.
fn secured_config(
    dir: &Path,
    who: &Identity,
    network: &str,
    nodes: usize,
    listen: &[String],
    connect: &[String],
) -> Result<zenoh::Config, HarnessError> {
    diffusion_node::security::secured_config(dir, who, network, nodes, listen, connect)
        .map_err(|e| HarnessError::Zenoh(e.to_string()))
}

/// The secured harness's router on a fresh loopback port: `(session, tls endpoint)`.
async fn open_router(
    dir: &Path,
    network: &str,
    nodes: usize,
) -> Result<(Session, String), HarnessError> {
    loopback::open_on_free_port("tls", |endpoint| {
        secured_config(
            dir,
            &Identity::Router,
            network,
            nodes,
            &[endpoint.to_string()],
            &[],
        )
    })
    .await
}

/// A client session of `who` to the secured harness's router at `endpoint` (with a router
/// link, or an error).
pub async fn open_secured(
    dir: &Path,
    who: &Identity,
    network: &str,
    nodes: usize,
    endpoint: &str,
) -> Result<Session, HarnessError> {
    let config = secured_config(dir, who, network, nodes, &[], &[endpoint.to_string()])?;
    let session = zenoh::open(config).await.map_err(|e| HarnessError::Open {
        endpoint: endpoint.to_string(),
        attempts: 1,
        reason: format!("as {who}: {e}"),
    })?;
    if let Some(problem) =
        diffusion_node::security::await_router(&session, Duration::from_secs(10)).await
    {
        return Err(HarnessError::Open {
            endpoint: endpoint.to_string(),
            attempts: 1,
            reason: format!("as {who}: {problem}"),
        });
    }
    Ok(session)
}

/// A session listening on `endpoint` again (after a kill).
async fn reopen(endpoint: &str, connect: &[String]) -> Result<Session, HarnessError> {
    let mut reason = String::new();
    for _ in 0..REOPEN_ATTEMPTS {
        match zenoh::open(session_config(endpoint, connect)?).await {
            Ok(session) => return Ok(session),
            Err(e) => reason = e.to_string(),
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    Err(HarnessError::Open {
        endpoint: endpoint.to_string(),
        attempts: REOPEN_ATTEMPTS,
        reason,
    })
}

/// Closes `session`, giving up after `timeout` (it can block under loss).
async fn close(session: Session, timeout: Duration) {
    if let Ok(Err(e)) = tokio::time::timeout(timeout, session.close()).await {
        tracing::debug!("closing a session: {e}");
    }
}

fn lock(observed: &Mutex<Observed>) -> MutexGuard<'_, Observed> {
    observed.lock().unwrap_or_else(|e| e.into_inner())
}

/// The control service of network `config.network` on `session`, its router in-process.
async fn open_control(
    session: &Session,
    config: &HarnessConfig,
    options: ApiOptions,
) -> Result<Control, HarnessError> {
    let options = ApiOptions {
        telemetry_hz: config.telemetry_hz,
        ..options
    };
    let (state, nodes) = diffusion_control::zenoh_state(
        session,
        &config.network,
        config.scenario.clone(),
        config.scheme,
        options,
    )
    .await
    .map_err(|e| HarnessError::Control(e.to_string()))?;
    let router = diffusion_control::router(state.clone());
    Ok(Control {
        state,
        nodes,
        router,
    })
}

impl Harness {
    /// Opens the observer and one session per node, starts every node, and returns once the
    /// observer sees every node's liveliness token (within `startup_timeout`).
    pub async fn start(config: HarnessConfig) -> Result<Self, HarnessError> {
        let n = config.scenario.nodes();
        let schemes = config.scenario.schemes.len();
        if config.scheme >= schemes {
            return Err(HarnessError::NoSuchScheme {
                index: config.scheme,
                schemes,
            });
        }
        let keys = Keys::new(&config.network);
        let (router, observer, observer_endpoint) = match &config.security {
            None => {
                let (observer, endpoint) = open_fresh(&[]).await?;
                (None, observer, endpoint)
            }
            Some(dir) => {
                let (router, endpoint) = open_router(dir, &config.network, n).await?;
                let observer =
                    open_secured(dir, &Identity::Observer, &config.network, n, &endpoint).await?;
                (Some(router), observer, endpoint)
            }
        };
        let control_session = match (&config.security, &config.control) {
            (Some(dir), Some(_)) => Some(
                open_secured(
                    dir,
                    &Identity::Control,
                    &config.network,
                    n,
                    &observer_endpoint,
                )
                .await?,
            ),
            _ => None,
        };
        let observed = Arc::new(Mutex::new(Observed {
            views: vec![View::default(); n],
            capacity: config.history.max(1),
        }));
        let telemetry = {
            let observed = observed.clone();
            observer
                .declare_subscriber(keys.all_telemetry())
                .callback(move |sample| {
                    if let Ok(t) = pb::Telemetry::decode(&*sample.payload().to_bytes()) {
                        lock(&observed).telemetry(t);
                    }
                })
                .await
                .map_err(zenoh_err)?
        };
        let alive = {
            let (observed, keys) = (observed.clone(), keys.clone());
            observer
                .liveliness()
                .declare_subscriber(keys.all_alive())
                .history(true)
                .callback(move |sample| {
                    let Some(k) = keys.alive_id(sample.key_expr().as_str()) else {
                        return;
                    };
                    let mut o = lock(&observed);
                    if let Some(view) = k.checked_sub(1).and_then(|i| o.views.get_mut(i)) {
                        view.alive = sample.kind() == SampleKind::Put;
                    }
                })
                .await
                .map_err(zenoh_err)?
        };
        let control = match &config.control {
            Some(options) => Some(
                open_control(
                    control_session.as_ref().unwrap_or(&observer),
                    &config,
                    options.clone(),
                )
                .await?,
            ),
            None => None,
        };
        let mut harness = Self {
            control,
            root: CancellationToken::new(),
            observer: Some(observer),
            observer_endpoint,
            router,
            control_session,
            observed,
            _subscribers: vec![telemetry, alive],
            slots: Vec::with_capacity(n),
            keys,
            config,
        };
        // Every session first, then every node, so that they start close together.
        let mut sessions = Vec::with_capacity(n);
        for k in 0..n {
            let (session, endpoint) = match &harness.config.security {
                None if harness.shared() => {
                    (harness.shared_session()?, harness.observer_endpoint.clone())
                }
                None => open_fresh(&harness.connect_list(k, |j| j < k)).await?,
                Some(dir) => {
                    let endpoint = harness.observer_endpoint.clone();
                    let who = Identity::Node(k + 1);
                    let s = open_secured(dir, &who, &harness.config.network, n, &endpoint).await?;
                    (s, endpoint)
                }
            };
            harness.slots.push(Slot {
                endpoint,
                inspector: Arc::new(Inspector::default()),
                running: None,
            });
            sessions.push(session);
        }
        for (k, session) in sessions.into_iter().enumerate() {
            harness.launch(k, session);
        }
        let waited = harness.config.startup_timeout;
        if harness
            .wait_until(|h| h.alive().iter().all(|&a| a), waited)
            .await
            .is_err()
        {
            let missing = (0..n).filter(|&k| !harness.alive()[k]).collect();
            // best effort: the startup error is what matters
            let _ = harness.shutdown().await;
            return Err(HarnessError::Startup { missing, waited });
        }
        Ok(harness)
    }

    /// The observer's endpoint and those of the nodes `k` is linked with and `pick` selects.
    fn connect_list(&self, k: usize, pick: impl Fn(usize) -> bool) -> Vec<String> {
        let linked: Vec<usize> = match self.config.links {
            LinkPlan::Clique => (0..self.config.scenario.nodes())
                .filter(|&j| j != k)
                .collect(),
            LinkPlan::Neighbours => self.config.scenario.topology.neighbours(k).to_vec(),
            LinkPlan::Shared => Vec::new(),
        };
        std::iter::once(self.observer_endpoint.clone())
            .chain(
                linked
                    .into_iter()
                    .filter(|&j| pick(j))
                    .filter_map(|j| self.slots.get(j).map(|s| s.endpoint.clone())),
            )
            .collect()
    }

    /// Whether the nodes run on the observer's session ([`LinkPlan::Shared`], unsecured).
    fn shared(&self) -> bool {
        self.config.links == LinkPlan::Shared && self.config.security.is_none()
    }

    /// The observer's session, for a node of a shared harness.
    fn shared_session(&self) -> Result<Session, HarnessError> {
        self.observer
            .clone()
            .ok_or_else(|| HarnessError::Zenoh("the harness is stopped".into()))
    }

    fn spec(&self, k: usize) -> NodeSpec {
        let c = &self.config;
        let mut spec = NodeSpec::new(c.network.clone(), c.scenario.clone(), c.scheme, k, c.seed);
        spec.iterations = c.iterations;
        spec.mode = c.mode;
        spec.red_team = c.red_team;
        spec.keyframe_every = c.keyframe_every;
        spec.telemetry_hz = c.telemetry_hz;
        spec.round_timeout = c.round_timeout;
        spec.startup_timeout = c.startup_timeout;
        spec.stale_after = c.stale_after;
        spec.faults = c.faults.clone();
        spec.inspector = Some(self.slots[k].inspector.clone());
        spec
    }

    fn launch(&mut self, k: usize, session: Session) {
        let spec = self.spec(k);
        let token = self.root.child_token();
        let task = {
            let (session, token) = (session.clone(), token.clone());
            tokio::spawn(async move { run_node(&session, spec, token).await })
        };
        self.slots[k].running = Some(Running {
            session,
            token,
            task,
        });
    }

    fn check_index(&self, k: usize) -> Result<(), HarnessError> {
        if k < self.slots.len() {
            Ok(())
        } else {
            Err(HarnessError::NoSuchNode {
                index: k,
                nodes: self.slots.len(),
            })
        }
    }

    fn control(&self) -> Result<&Control, HarnessError> {
        self.control
            .as_ref()
            .ok_or_else(|| HarnessError::Control("not started (HarnessConfig::control)".into()))
    }

    /// The control service's state (its current version).
    pub fn control_state(&self) -> Result<&ControlState, HarnessError> {
        Ok(&self.control()?.state)
    }

    /// The control service's view of the nodes (which version each acknowledged).
    pub fn control_nodes(&self) -> Result<&Arc<ZenohNodes>, HarnessError> {
        Ok(&self.control()?.nodes)
    }

    /// Stops the control service (what a crash or `docker compose restart control` does to
    /// it): its router, its `config` publisher and queryable and its subscribers go away; the
    /// nodes keep running what they run. Its state file, if any, stays.
    pub fn stop_control(&mut self) -> Result<(), HarnessError> {
        self.control()?;
        self.control = None;
        Ok(())
    }

    /// Starts the control service again with `options` (the same state file, another, or
    /// none), as a restarted `diffusion control` would, on the same session.
    pub async fn start_control(&mut self, options: ApiOptions) -> Result<(), HarnessError> {
        if self.control.is_some() {
            return Err(HarnessError::Control("already running".into()));
        }
        let session = match (&self.control_session, &self.observer) {
            (Some(s), _) | (None, Some(s)) => s,
            (None, None) => return Err(HarnessError::Control("harness stopped".into())),
        };
        self.control = Some(open_control(session, &self.config, options).await?);
        Ok(())
    }

    /// One request to the control API: `body` is sent as JSON; `headers` are added as given
    /// (e.g. `("if-match", "\"3\"")`, `("authorization", "Bearer …")`).
    pub async fn api(
        &self,
        method: Method,
        path: &str,
        body: Option<serde_json::Value>,
        headers: &[(&str, &str)],
    ) -> Result<ApiResponse, HarnessError> {
        let router = self.control()?.router.clone();
        let mut request = Request::builder().method(method).uri(path);
        for (name, value) in headers {
            request = request.header(*name, *value);
        }
        let request = match body {
            Some(json) => request
                .header("content-type", "application/json")
                .body(Body::from(json.to_string())),
            None => request.body(Body::empty()),
        }
        .map_err(|e| HarnessError::Control(format!("building the request: {e}")))?;
        let response = router
            .oneshot(request)
            .await
            .map_err(|e| HarnessError::Control(format!("the router failed: {e}")))?;
        let status = response.status();
        let etag = response
            .headers()
            .get("etag")
            .and_then(|v| v.to_str().ok())
            .map(str::to_string);
        let bytes = axum::body::to_bytes(response.into_body(), 16 << 20)
            .await
            .map_err(|e| HarnessError::Control(format!("reading the response: {e}")))?;
        let text = String::from_utf8_lossy(&bytes).into_owned();
        let body = serde_json::from_slice(&bytes).unwrap_or(serde_json::Value::Null);
        Ok(ApiResponse {
            status,
            etag,
            body,
            text,
        })
    }

    /// The endpoint the nodes connect to: the observer's (a peer mesh), or the router's
    /// `tls/` endpoint (secured).
    pub fn endpoint(&self) -> &str {
        &self.observer_endpoint
    }

    /// Secured: a new client session of `who` to the router, with that identity's certificate
    /// (an impostor holding node 3's certificate, an observer tool, ...).
    pub async fn open_as(&self, who: &Identity) -> Result<Session, HarnessError> {
        let dir = self
            .config
            .security
            .as_ref()
            .ok_or_else(|| HarnessError::Zenoh("the harness is not secured".into()))?;
        open_secured(
            dir,
            who,
            &self.config.network,
            self.slots.len(),
            &self.observer_endpoint,
        )
        .await
    }

    /// Number of nodes.
    pub fn nodes(&self) -> usize {
        self.slots.len()
    }

    /// The configuration it runs.
    pub fn config(&self) -> &HarnessConfig {
        &self.config
    }

    /// The key expressions of the network.
    pub fn keys(&self) -> &Keys {
        &self.keys
    }

    /// The faults every node consults (0-based node ids).
    pub fn faults(&self) -> &Faults {
        &self.config.faults
    }

    /// The observer's session (any zenoh client of the network could do what it does).
    pub fn observer(&self) -> Option<&Session> {
        self.observer.as_ref()
    }

    /// Whether node `k` was started and not killed (it may have finished its iterations).
    pub fn is_running(&self, k: usize) -> bool {
        self.slots.get(k).is_some_and(|s| s.running.is_some())
    }

    /// Whether node `k`'s task has ended (its iterations done, or it failed).
    pub fn is_finished(&self, k: usize) -> bool {
        self.slots
            .get(k)
            .and_then(|s| s.running.as_ref())
            .is_some_and(|r| r.task.is_finished())
    }

    /// Per node: whether the observer sees its liveliness token.
    pub fn alive(&self) -> Vec<bool> {
        lock(&self.observed).views.iter().map(|v| v.alive).collect()
    }

    /// Per node: the latest telemetry the observer received (of its current incarnation).
    pub fn latest(&self) -> Vec<Option<pb::Telemetry>> {
        lock(&self.observed)
            .views
            .iter()
            .map(|v| v.latest.clone())
            .collect()
    }

    /// The latest telemetry of node `k`.
    pub fn telemetry(&self, k: usize) -> Option<pb::Telemetry> {
        lock(&self.observed)
            .views
            .get(k)
            .and_then(|v| v.latest.clone())
    }

    /// Telemetry reports the observer received from node `k`, all its incarnations (compare
    /// with [`NodeReport::telemetry_reports`]).
    pub fn reports_received(&self, k: usize) -> u64 {
        lock(&self.observed).views.get(k).map_or(0, |v| v.received)
    }

    /// The last iteration node `k` reported (0: nothing yet).
    pub fn iteration(&self, k: usize) -> u64 {
        self.telemetry(k).map_or(0, |t| t.seq)
    }

    /// The `(seq, msd)` telemetry samples of node `k`'s current incarnation, oldest first
    /// (at most [`HarnessConfig::history`]; telemetry lost on the way is simply absent).
    pub fn history(&self, k: usize) -> Vec<(u64, f64)> {
        lock(&self.observed)
            .views
            .get(k)
            .map(|v| v.history.iter().copied().collect())
            .unwrap_or_default()
    }

    /// Network MSD in dB: the mean over running nodes of their latest MSD (linear), in dB;
    /// `None` until every running node reported one.
    pub fn network_msd_db(&self) -> Option<f64> {
        let running: Vec<usize> = (0..self.nodes()).filter(|&k| self.is_running(k)).collect();
        let o = lock(&self.observed);
        let msd: Option<Vec<f64>> = running
            .iter()
            .map(|&k| o.views[k].latest.as_ref().and_then(|t| t.msd))
            .collect();
        let msd = msd.filter(|m| !m.is_empty())?;
        Some(db(msd.iter().sum::<f64>() / msd.len() as f64))
    }

    /// The MSD (linear) of `nodes` averaged over their telemetry with seq in `seqs`: each
    /// node's samples are averaged, then the nodes (so every node weighs the same whatever
    /// telemetry was lost). `None` if a node has no sample there.
    pub fn mean_msd(&self, nodes: &[usize], seqs: RangeInclusive<u64>) -> Option<f64> {
        let o = lock(&self.observed);
        let mut total = 0.0;
        for &k in nodes {
            let (sum, count) = o
                .views
                .get(k)?
                .history
                .iter()
                .filter(|(s, _)| seqs.contains(s))
                .fold((0.0, 0usize), |(sum, n), (_, m)| (sum + m, n + 1));
            if count == 0 {
                return None;
            }
            total += sum / count as f64;
        }
        (!nodes.is_empty()).then(|| total / nodes.len() as f64)
    }

    /// Polls `pred` every 10 ms until it holds, or fails after `timeout`.
    pub async fn wait_until(
        &self,
        mut pred: impl FnMut(&Self) -> bool,
        timeout: Duration,
    ) -> Result<(), HarnessError> {
        let deadline = tokio::time::Instant::now() + timeout;
        loop {
            if pred(self) {
                return Ok(());
            }
            if tokio::time::Instant::now() >= deadline {
                return Err(HarnessError::Timeout(timeout));
            }
            tokio::time::sleep(POLL).await;
        }
    }

    /// Waits until every running node's task has ended (with `iterations` set).
    pub async fn wait_finished(&self, timeout: Duration) -> Result<(), HarnessError> {
        self.wait_until(
            |h| (0..h.nodes()).all(|k| !h.is_running(k) || h.is_finished(k)),
            timeout,
        )
        .await
    }

    /// Node `k`'s state between two steps of its loop: its replicas of its neighbours.
    pub async fn inspect(&self, k: usize, timeout: Duration) -> Result<Inspection, HarnessError> {
        self.check_index(k)?;
        if !self.is_running(k) || self.is_finished(k) {
            return Err(HarnessError::WrongState {
                index: k,
                state: "not running",
            });
        }
        let rx = self.slots[k].inspector.request();
        match tokio::time::timeout(timeout, rx).await {
            Ok(Ok(inspection)) => Ok(inspection),
            _ => Err(HarnessError::Inspect {
                index: k,
                waited: timeout,
            }),
        }
    }

    /// Compares each of node `k`'s replicas with its sender's snapshot at the seq the replica
    /// applied last, fetched from the sender's `state` queryable (`?seq=s`) by the observer.
    /// The sender keeps its last 64 snapshots, so this works while the receiver is less than
    /// 64 updates behind (otherwise the replica is counted as unavailable).
    pub async fn check_replicas(
        &self,
        k: usize,
        timeout: Duration,
    ) -> Result<ReplicaCheck, HarnessError> {
        let inspection = self.inspect(k, timeout).await?;
        let observer = self.observer.as_ref().ok_or(HarnessError::WrongState {
            index: k,
            state: "stopped",
        })?;
        let mut check = ReplicaCheck {
            node: k,
            iteration: inspection.iteration,
            ..ReplicaCheck::default()
        };
        for r in inspection.replicas {
            if !r.live {
                check.not_live.push(r.neighbour);
                continue;
            }
            if r.behind {
                check.behind.push(r.neighbour);
                continue;
            }
            let snapshot = if r.applied == 0 {
                None
            } else {
                let selector = format!("{}?seq={}", self.keys.state(r.neighbour + 1), r.applied);
                let mut found = None;
                if let Ok(replies) = observer.get(&selector).timeout(timeout).await {
                    while let Ok(reply) = replies.recv_async().await {
                        if let Ok(sample) = reply.into_result()
                            && let Ok(s) = Snapshot::decode(&sample.payload().to_bytes())
                            && s.sender as usize == r.neighbour + 1
                            && s.seq == r.applied
                        {
                            found = Some(s);
                            break;
                        }
                    }
                }
                found
            };
            match snapshot {
                None => check.unavailable.push(r.neighbour),
                Some(s) if s.replica == r.replica => check.equal += 1,
                Some(_) => check.mismatches.push((r.neighbour, r.applied)),
            }
        }
        Ok(check)
    }

    /// Checks the replicas of `nodes` until every one agrees with its sender, or a mismatch
    /// is found, or `timeout`: the last checks either way (see [`ReplicaCheck::agrees`]).
    pub async fn wait_replicas_agree(
        &self,
        nodes: &[usize],
        timeout: Duration,
    ) -> Result<Vec<ReplicaCheck>, HarnessError> {
        let deadline = tokio::time::Instant::now() + timeout;
        loop {
            let mut checks = Vec::with_capacity(nodes.len());
            for &k in nodes {
                checks.push(self.check_replicas(k, Duration::from_secs(2)).await?);
            }
            let mismatch = checks.iter().any(|c| !c.mismatches.is_empty());
            if mismatch
                || checks.iter().all(ReplicaCheck::agrees)
                || tokio::time::Instant::now() >= deadline
            {
                return Ok(checks);
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    /// Stops node `k`: cancels it, waits for its report (bounded), closes its session
    /// (bounded). Its neighbours see its liveliness token go.
    pub async fn kill(&mut self, k: usize) -> Result<NodeReport, HarnessError> {
        self.check_index(k)?;
        let running = self.slots[k]
            .running
            .take()
            .ok_or(HarnessError::WrongState {
                index: k,
                state: "not running",
            })?;
        let result = self.end(k, running).await;
        lock(&self.observed).views[k].latest = None;
        result
    }

    /// Cancels a node, collects its report and closes its session.
    async fn end(&self, k: usize, running: Running) -> Result<NodeReport, HarnessError> {
        let Running {
            session,
            token,
            mut task,
        } = running;
        token.cancel();
        let waited = self.config.close_timeout;
        let result = match tokio::time::timeout(waited, &mut task).await {
            Ok(Ok(Ok(report))) => Ok(report),
            Ok(Ok(Err(source))) => Err(HarnessError::Node { index: k, source }),
            Ok(Err(e)) => Err(HarnessError::Task {
                index: k,
                reason: e.to_string(),
            }),
            Err(_) => {
                task.abort();
                Err(HarnessError::StopTimeout { index: k, waited })
            }
        };
        // a shared session is the observer's: the node's declarations went with its task
        if !self.shared() {
            close(session, waited).await;
        }
        result
    }

    /// Starts node `k` again, from scratch (iteration 1, zero estimate), on a new session
    /// listening on its old endpoint and linked again with the nodes of its plan.
    pub async fn restart(&mut self, k: usize) -> Result<(), HarnessError> {
        self.check_index(k)?;
        if self.slots[k].running.is_some() {
            return Err(HarnessError::WrongState {
                index: k,
                state: "running",
            });
        }
        let session = match &self.config.security {
            None if self.shared() => self.shared_session()?,
            None => {
                let connect = self.connect_list(k, |_| true);
                reopen(&self.slots[k].endpoint, &connect).await?
            }
            Some(dir) => {
                let n = self.slots.len();
                let who = Identity::Node(k + 1);
                open_secured(dir, &who, &self.config.network, n, &self.observer_endpoint).await?
            }
        };
        {
            let mut o = lock(&self.observed);
            let view = &mut o.views[k];
            view.latest = None;
            view.history.clear();
        }
        self.launch(k, session);
        Ok(())
    }

    /// Stops every node and closes every session; the reports of the nodes that were running
    /// (not killed), by index. The first node failure, if any, is the error.
    pub async fn stop(mut self) -> Result<Vec<NodeReport>, HarnessError> {
        self.shutdown().await
    }

    async fn shutdown(&mut self) -> Result<Vec<NodeReport>, HarnessError> {
        self.root.cancel();
        let mut reports = Vec::new();
        let mut first_error = None;
        for k in 0..self.slots.len() {
            if let Some(running) = self.slots[k].running.take() {
                match self.end(k, running).await {
                    Ok(r) => reports.push(r),
                    Err(e) => {
                        first_error.get_or_insert(e);
                    }
                }
            }
        }
        self._subscribers.clear();
        // the control's declarations live on the observer's session (or, secured, its own)
        self.control = None;
        for session in [
            self.control_session.take(),
            self.observer.take(),
            self.router.take(),
        ]
        .into_iter()
        .flatten()
        {
            close(session, self.config.close_timeout).await;
        }
        match first_error {
            Some(e) => Err(e),
            None => Ok(reports),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn telemetry(sender: u32, seq: u64, msd: f64) -> pb::Telemetry {
        pb::Telemetry {
            sender,
            seq,
            msd: Some(msd),
            ..pb::Telemetry::default()
        }
    }

    #[test]
    fn history_is_bounded_and_starts_again_when_a_node_restarts() {
        let mut o = Observed {
            views: vec![View::default(); 2],
            capacity: 3,
        };
        for seq in 1..=5 {
            o.telemetry(telemetry(2, seq, seq as f64));
        }
        o.telemetry(telemetry(3, 1, 1.0)); // not a node: ignored
        o.telemetry(telemetry(0, 1, 1.0));
        let h: Vec<_> = o.views[1].history.iter().copied().collect();
        assert_eq!(h, vec![(3, 3.0), (4, 4.0), (5, 5.0)]);
        assert!(o.views[0].latest.is_none());
        o.telemetry(telemetry(2, 1, 9.0)); // restarted
        let h: Vec<_> = o.views[1].history.iter().copied().collect();
        assert_eq!(h, vec![(1, 9.0)]);
        assert_eq!(o.views[1].latest.as_ref().map(|t| t.seq), Some(1));
    }

    #[test]
    fn session_configs_parse() {
        let config = session_config("tcp/127.0.0.1:7447", &["tcp/127.0.0.1:7448".into()]);
        assert!(config.is_ok(), "{:?}", config.err());
    }

    #[test]
    fn a_replica_check_agrees_only_when_everything_was_compared_and_equal() {
        let ok = ReplicaCheck {
            equal: 3,
            ..ReplicaCheck::default()
        };
        assert!(ok.agrees());
        for bad in [
            ReplicaCheck {
                mismatches: vec![(1, 4)],
                ..ok.clone()
            },
            ReplicaCheck {
                behind: vec![1],
                ..ok.clone()
            },
            ReplicaCheck {
                not_live: vec![1],
                ..ok.clone()
            },
            ReplicaCheck {
                unavailable: vec![1],
                ..ok.clone()
            },
        ] {
            assert!(!bad.agrees(), "{bad:?}");
        }
    }

    #[test]
    fn rss_is_read_where_there_is_procfs() {
        if std::path::Path::new("/proc/self/status").exists() {
            assert!(rss_bytes().is_some_and(|b| b > 0));
        }
    }
}
