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
//!    `NetworkConfig` (`version`, `nodes`, `scheme`, `mu`, `sigma`, `projection_std`,
//!    `weights` row-major `N x N`; see [`to_proto`]). It always answers, version 0 included.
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

use std::sync::{Arc, Mutex, MutexGuard, RwLock};
use std::time::{Duration, Instant};

use diffusion_estimator::Scenario;
use diffusion_proto::Keys;
use diffusion_proto::pb;
use prost::Message;
use thiserror::Error;
use tokio::net::TcpListener;
use tokio::sync::watch;
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;
use zenoh::Session;
use zenoh::bytes::ZBytes;
use zenoh::handlers::RingChannel;
use zenoh::key_expr::KeyExpr;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::sample::{Sample, SampleKind};

use crate::api::serve;
use crate::config::Versioned;
use crate::nodes::{ApplyFuture, ApplyOutcome, NodeLive, Nodes};
use crate::options::ApiOptions;
use crate::state::{ControlState, StartError};
use crate::validate::ValidConfig;

/// How often [`Nodes::apply`] republishes a version until every live node acknowledged it.
pub const REPUBLISH_PERIOD: Duration = Duration::from_millis(200);

/// The longest period between two reconciliation publications (module docs, item 5).
pub const RECONCILE_MAX_PERIOD: Duration = Duration::from_secs(5);

/// Queries on `config` buffered for the answering task; beyond that the oldest is dropped.
pub const QUERY_QUEUE: usize = 64;

/// Largest `ConfigAck` or `Telemetry` accepted, in bytes (bigger ones are ignored).
pub const MAX_NODE_MESSAGE_BYTES: usize = diffusion_proto::MAX_MESSAGE_BYTES;

/// Why [`ZenohNodes::new`] failed.
#[derive(Debug, Error)]
pub enum ZenohNodesError {
    #[error(
        "network name {name:?} cannot be used in key expressions: {reason} (use letters, digits, '-', '_', '.')"
    )]
    BadNetwork { name: String, reason: String },
    #[error("the initial configuration is for {config} nodes, but the network has {nodes}")]
    NodeCount { config: usize, nodes: usize },
    #[error("a network needs at least one node")]
    NoNodes,
    #[error("declaring {what} on zenoh failed: {message}")]
    Zenoh { what: &'static str, message: String },
}

/// Why [`serve_zenoh`] (or [`zenoh_state`]) stopped.
#[derive(Debug, Error)]
pub enum ServeError {
    #[error(transparent)]
    Start(#[from] StartError),
    #[error(transparent)]
    Nodes(#[from] ZenohNodesError),
    #[error("the control API failed: {0}")]
    Io(#[from] std::io::Error),
}

/// The wire form of a version, as published on and served from `config`.
pub fn to_proto(config: &Versioned<ValidConfig>) -> pb::NetworkConfig {
    let c = &config.config;
    // the weights on the graph's links only: every node has the graph
    let links = diffusion_proto::LinkWeights::of(c.weights().matrix(), &c.base().topology);
    pb::NetworkConfig {
        version: config.version,
        nodes: u32::try_from(c.nodes()).unwrap_or(u32::MAX),
        scheme: Some(scheme_to_proto(c.scheme())),
        mu: c.mu().to_vec(),
        sigma: c.sigma().to_vec(),
        projection_std: c.projection_std(),
        self_weights: links.self_weights,
        link_weights: links.links,
        symmetric: links.symmetric,
        telemetry_hz: c.telemetry_hz(),
        resilience: c.config().resilience.is_on().then(|| pb::Resilience {
            exclude: u32::try_from(c.config().resilience.exclude).unwrap_or(u32::MAX),
            window: u32::try_from(c.config().resilience.window).unwrap_or(u32::MAX),
        }),
    }
}

/// The wire form of a scheme (`reduced-dim` carries its rank `r`).
pub use diffusion_proto::scheme_to_proto;

/// What is known of one node.
#[derive(Debug, Default)]
struct Seen {
    /// Liveliness tokens of this id present (a restarted node's new token can arrive before
    /// the old one's removal).
    tokens: u32,
    /// Heard of at all (token, ack or telemetry): only those appear in [`Nodes::live`].
    heard: bool,
    /// The highest version it acknowledged (by `ConfigAck` or telemetry).
    acked: Option<u64>,
    /// The version its latest ack or telemetry named.
    running: u64,
    telemetry: Option<pb::Telemetry>,
    last_seen: Option<Instant>,
    /// What cannot be trusted in its latest telemetry ([`distrust`]).
    distrust: Option<String>,
}

/// Beyond this magnitude an estimate is no estimate (the nodes' default
/// `limits.max_abs_value`): the node diverged, or lies.
const MAX_ESTIMATE: f64 = 1e4;

/// What cannot be trusted in a telemetry report: a non-finite or negative MSD, a non-finite
/// estimate or one beyond [`MAX_ESTIMATE`], an estimate of another dimension than its peers'.
fn distrust(t: &pb::Telemetry) -> Option<String> {
    if t.estimate.iter().any(|x| !x.is_finite()) {
        return Some("reports a non-finite estimate".into());
    }
    if let Some(msd) = t.msd
        && !(msd.is_finite() && msd >= 0.0)
    {
        return Some(format!("reports an impossible MSD ({msd})"));
    }
    let largest = t.estimate.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    if largest > MAX_ESTIMATE {
        return Some(format!(
            "reports an estimate of magnitude {largest:.3e}, beyond {MAX_ESTIMATE:e}: diverged or lying"
        ));
    }
    None
}

impl Seen {
    fn alive(&self) -> bool {
        self.tokens > 0
    }

    fn has_applied(&self, version: u64) -> bool {
        self.acked.is_some_and(|a| a >= version)
    }

    /// The node says it runs `version`; it acknowledges only a version this service issued
    /// (`<= issued`): one it never issued (a forged ack, `u64::MAX`) is shown as a problem
    /// and never counts as applied.
    fn acknowledge(&mut self, version: u64, issued: u64) -> bool {
        self.running = version;
        if version > issued || self.has_applied(version) {
            return false;
        }
        self.acked = Some(version);
        true
    }
}

/// The current version and its encoding.
struct Current {
    config: Arc<Versioned<ValidConfig>>,
    bytes: ZBytes,
}

/// State shared with the zenoh callbacks.
struct Shared {
    keys: Keys,
    nodes: Mutex<Vec<Seen>>,
    /// Bumped whenever liveliness or an acknowledgement changes.
    changed: watch::Sender<u64>,
    current: RwLock<Current>,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Vec<Seen>> {
        self.nodes.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn bump(&self) {
        self.changed.send_modify(|g| *g = g.wrapping_add(1));
    }

    fn current(&self) -> (Arc<Versioned<ValidConfig>>, ZBytes) {
        let c = self.current.read().unwrap_or_else(|e| e.into_inner());
        (Arc::clone(&c.config), c.bytes.clone())
    }

    /// The newest version this service issued (its current one).
    fn issued(&self) -> u64 {
        self.current
            .read()
            .unwrap_or_else(|e| e.into_inner())
            .config
            .version
    }

    fn set_current(&self, config: Arc<Versioned<ValidConfig>>, bytes: ZBytes) {
        *self.current.write().unwrap_or_else(|e| e.into_inner()) = Current { config, bytes };
    }

    /// The 0-based index of a node id from a key, if it is one of ours.
    fn index(&self, id: Option<usize>, n: usize) -> Option<usize> {
        id.filter(|k| (1..=n).contains(k)).map(|k| k - 1)
    }

    fn on_alive(&self, sample: &Sample) {
        let mut nodes = self.lock();
        let n = nodes.len();
        let Some(i) = self.index(self.keys.alive_id(sample.key_expr().as_str()), n) else {
            return;
        };
        let seen = &mut nodes[i];
        match sample.kind() {
            SampleKind::Put => {
                seen.tokens = seen.tokens.saturating_add(1);
                seen.heard = true;
                seen.last_seen = Some(Instant::now());
            }
            SampleKind::Delete => seen.tokens = seen.tokens.saturating_sub(1),
        }
        drop(nodes);
        self.bump();
    }

    fn on_ack(&self, sample: &Sample) {
        let key = sample.key_expr().as_str();
        let Some(ack) = decode::<pb::ConfigAck>(sample) else {
            tracing::debug!(key, "ignored a malformed ConfigAck");
            return;
        };
        let mut nodes = self.lock();
        let n = nodes.len();
        let Some(i) = self.index(self.keys.node_id(key), n) else {
            return;
        };
        if ack.node as usize != i + 1 {
            tracing::debug!(
                key,
                node = ack.node,
                "ignored a ConfigAck naming another node"
            );
            return;
        }
        let seen = &mut nodes[i];
        seen.heard = true;
        seen.last_seen = Some(Instant::now());
        let issued = self.issued();
        let newer = seen.acknowledge(ack.version, issued);
        drop(nodes);
        if newer {
            tracing::debug!(node = i + 1, version = ack.version, seq = ack.seq, "ack");
            self.bump();
        }
    }

    fn on_telemetry(&self, sample: &Sample) {
        let key = sample.key_expr().as_str();
        let Some(t) = decode::<pb::Telemetry>(sample) else {
            tracing::debug!(key, "ignored malformed telemetry");
            return;
        };
        let mut nodes = self.lock();
        let n = nodes.len();
        let Some(i) = self.index(self.keys.node_id(key), n) else {
            return;
        };
        if t.sender as usize != i + 1 {
            tracing::debug!(
                key,
                sender = t.sender,
                "ignored telemetry naming another node"
            );
            return;
        }
        let issued = self.issued();
        let seen = &mut nodes[i];
        seen.heard = true;
        seen.last_seen = Some(Instant::now());
        let newer = seen.acknowledge(t.config_version, issued);
        seen.distrust = distrust(&t);
        seen.telemetry = Some(t);
        drop(nodes);
        if newer {
            self.bump();
        }
    }
}

fn decode<M: Message + Default>(sample: &Sample) -> Option<M> {
    let payload = sample.payload();
    if payload.len() > MAX_NODE_MESSAGE_BYTES {
        return None;
    }
    M::decode(&*payload.to_bytes()).ok()
}

fn zenoh_err(what: &'static str) -> impl FnOnce(zenoh::Error) -> ZenohNodesError {
    move |e| ZenohNodesError::Zenoh {
        what,
        message: e.to_string(),
    }
}

fn check_network(name: &str) -> Result<(), ZenohNodesError> {
    let bad = |reason: &str| ZenohNodesError::BadNetwork {
        name: name.to_string(),
        reason: reason.to_string(),
    };
    if name.is_empty() {
        return Err(bad("it is empty"));
    }
    if let Some(c) = name.chars().find(|c| "/*$?#".contains(*c)) {
        return Err(bad(&format!("it contains {c:?}")));
    }
    KeyExpr::try_from(format!("diffusion/{name}/config"))
        .map(drop)
        .map_err(|e| bad(&e.to_string()))
}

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

impl Drop for ZenohNodes {
    fn drop(&mut self) {
        // The task owns the queryable: aborting it undeclares it.
        self.queryable.abort();
        self.reconcile.abort();
    }
}

impl ZenohNodes {
    /// Declares the subscribers, the `config` publisher and queryable for network `network`
    /// of `nodes` nodes, serving `initial` (usually version 0) until the first
    /// [`Nodes::apply`]. Must run inside a multi-thread tokio runtime.
    pub async fn new(
        session: &Session,
        network: &str,
        nodes: usize,
        initial: Arc<Versioned<ValidConfig>>,
    ) -> Result<Self, ZenohNodesError> {
        check_network(network)?;
        if nodes == 0 {
            return Err(ZenohNodesError::NoNodes);
        }
        if initial.config.nodes() != nodes {
            return Err(ZenohNodesError::NodeCount {
                config: initial.config.nodes(),
                nodes,
            });
        }
        let keys = Keys::new(network);
        let bytes = ZBytes::from(to_proto(&initial).encode_to_vec());
        let shared = Arc::new(Shared {
            keys: keys.clone(),
            nodes: Mutex::new((0..nodes).map(|_| Seen::default()).collect()),
            changed: watch::Sender::new(0),
            current: RwLock::new(Current {
                config: initial,
                bytes,
            }),
        });

        let mut subscribers = Vec::with_capacity(3);
        let s = Arc::clone(&shared);
        subscribers.push(
            session
                .liveliness()
                .declare_subscriber(keys.all_alive())
                .history(true)
                .callback(move |sample| s.on_alive(&sample))
                .await
                .map_err(zenoh_err("the liveliness subscriber"))?,
        );
        let s = Arc::clone(&shared);
        subscribers.push(
            session
                .declare_subscriber(keys.all_acks())
                .callback(move |sample| s.on_ack(&sample))
                .await
                .map_err(zenoh_err("the ack subscriber"))?,
        );
        let s = Arc::clone(&shared);
        subscribers.push(
            session
                .declare_subscriber(keys.all_telemetry())
                .callback(move |sample| s.on_telemetry(&sample))
                .await
                .map_err(zenoh_err("the telemetry subscriber"))?,
        );
        let publisher = Arc::new(
            session
                .declare_publisher(keys.config())
                .await
                .map_err(zenoh_err("the config publisher"))?,
        );
        let queryable = session
            .declare_queryable(keys.config())
            .with(RingChannel::new(QUERY_QUEUE))
            .await
            .map_err(zenoh_err("the config queryable"))?;
        let queryable = {
            let shared = Arc::clone(&shared);
            let key = keys.config();
            tokio::spawn(async move {
                while let Ok(query) = queryable.recv_async().await {
                    let (config, bytes) = shared.current();
                    match query.reply(key.as_str(), bytes).await {
                        Ok(()) => tracing::debug!(version = config.version, "served config"),
                        Err(e) => tracing::debug!("config reply failed: {e}"),
                    }
                }
            })
        };
        let reconcile = tokio::spawn(reconcile(Arc::clone(&shared), Arc::clone(&publisher)));
        tracing::info!(prefix = keys.prefix(), nodes, "control declared on zenoh");
        Ok(Self {
            shared,
            publisher,
            queryable,
            reconcile,
            _subscribers: subscribers,
        })
    }

    /// The version the queryable serves (the latest one handed to [`Nodes::apply`]).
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

    async fn distribute(
        &self,
        config: Arc<Versioned<ValidConfig>>,
        timeout: Duration,
    ) -> ApplyOutcome {
        let start = tokio::time::Instant::now();
        let deadline = start + timeout;
        let version = config.version;
        let bytes = ZBytes::from(to_proto(&config).encode_to_vec());
        // Current first: a node that (re)joins from now on fetches this version.
        self.shared.set_current(config, bytes.clone());
        // Subscribed before the first look, so no change after it is missed.
        let mut changed = self.shared.changed.subscribe();
        let mut waited = vec![false; self.shared.lock().len()];
        let mut next_publish = start;
        let mut publications = 0u32;
        let complete = loop {
            let now = tokio::time::Instant::now();
            if now >= next_publish {
                if let Err(e) = self.publisher.put(bytes.clone()).await {
                    tracing::warn!(version, "publishing the config failed: {e}");
                }
                publications += 1;
                next_publish = now + REPUBLISH_PERIOD;
            }
            let complete = {
                let nodes = self.shared.lock();
                let mut complete = true;
                for (w, seen) in waited.iter_mut().zip(nodes.iter()) {
                    *w |= seen.alive();
                    complete &= !*w || seen.has_applied(version);
                }
                complete
            };
            if complete || tokio::time::Instant::now() >= deadline {
                break complete;
            }
            tokio::select! {
                _ = changed.changed() => {}
                _ = tokio::time::sleep_until(next_publish.min(deadline)) => {}
            }
        };
        let mut outcome = ApplyOutcome::default();
        for (i, (w, seen)) in waited.iter().zip(self.shared.lock().iter()).enumerate() {
            let id = i + 1;
            if seen.has_applied(version) {
                outcome.applied.push(id);
            } else if *w {
                outcome.pending.push(id);
            } else {
                outcome.not_live.push(id);
            }
        }
        tracing::debug!(
            version,
            complete,
            publications,
            elapsed_ms = start.elapsed().as_millis() as u64,
            ?outcome,
            "distributed"
        );
        outcome
    }
}

/// Sends the current version again while a live node runs an older one (module docs, item 5).
async fn reconcile(shared: Arc<Shared>, publisher: Arc<Publisher<'static>>) {
    let mut tick = tokio::time::interval(REPUBLISH_PERIOD);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut period = REPUBLISH_PERIOD;
    let mut next = tokio::time::Instant::now();
    let mut last_version = None;
    loop {
        tick.tick().await;
        let (config, bytes) = shared.current();
        let version = config.version;
        if last_version != Some(version) {
            last_version = Some(version);
            period = REPUBLISH_PERIOD;
        }
        let behind: Vec<usize> = shared
            .lock()
            .iter()
            .enumerate()
            .filter(|(_, s)| s.alive() && s.running < version)
            .map(|(i, _)| i + 1)
            .collect();
        let now = tokio::time::Instant::now();
        if behind.is_empty() {
            period = REPUBLISH_PERIOD;
            next = now;
            continue;
        }
        if now < next {
            continue;
        }
        tracing::debug!(
            version,
            ?behind,
            "nodes behind the current version: republished"
        );
        if let Err(e) = publisher.put(bytes).await {
            tracing::warn!(version, "republishing the config failed: {e}");
        }
        next = now + period;
        period = (period * 2).min(RECONCILE_MAX_PERIOD);
    }
}

impl Nodes for ZenohNodes {
    fn apply(&self, config: Arc<Versioned<ValidConfig>>, timeout: Duration) -> ApplyFuture<'_> {
        Box::pin(self.distribute(config, timeout))
    }

    fn live(&self) -> Vec<NodeLive> {
        let now = Instant::now();
        let issued = self.shared.issued();
        let current = self.current();
        let topology = &current.config.base().topology;
        let nodes = self.shared.lock();
        let n = nodes.len().min(topology.len());
        nodes
            .iter()
            .enumerate()
            .filter(|(_, s)| s.heard)
            .map(|(i, s)| {
                let mut live = NodeLive::new(i + 1);
                live.alive = s.alive();
                live.config_version = s.running;
                live.last_seen_secs = s
                    .last_seen
                    .map_or(0.0, |t| now.saturating_duration_since(t).as_secs_f64());
                if s.running > issued {
                    live.problems.push(format!(
                        "runs configuration {} which this control service never issued (its newest is {issued})",
                        s.running
                    ));
                }
                live.problems.extend(s.distrust.clone());
                if let Some(t) = &s.telemetry {
                    live.seq = t.seq;
                    live.msd = t.msd;
                    live.payload_bits_sent = t.payload_bits_sent;
                    live.encoded_bytes_sent = t.encoded_bytes_sent;
                    live.published_bytes = t
                        .encoded_bytes_sent
                        .saturating_add(t.telemetry_bytes_sent)
                        .saturating_add(t.ack_bytes_sent);
                    live.published_bytes_per_iteration = (t.seq > 0)
                        .then(|| live.published_bytes as f64 / t.seq as f64);
                    live.updates_received = t.updates_received;
                    live.updates_dropped = t.updates_dropped;
                    live.updates_rejected = t.updates_rejected;
                    live.resyncs = t.resyncs;
                    live.updates_sent = t.updates_sent;
                    live.exclusions = t.exclusions;
                    for &k in t.excluded.iter().take(n) {
                        let k = k as usize;
                        if (1..=n).contains(&k) && topology.are_linked(i, k - 1) {
                            live.excluded.push(k);
                        } else {
                            live.problems.push(format!(
                                "reports leaving out node {k}, which is not its neighbour"
                            ));
                            break;
                        }
                    }
                }
                live
            })
            .collect()
    }
}

/// The control state of network `network` on `session`: version 0 is scheme `scheme` (an
/// index) of `scenario`, distributed by a [`ZenohNodes`] (returned too, for callers that want
/// [`ZenohNodes::acked`] or the keys).
pub async fn zenoh_state(
    session: &Session,
    network: &str,
    scenario: Arc<Scenario>,
    scheme: usize,
    options: ApiOptions,
) -> Result<(ControlState, Arc<ZenohNodes>), ServeError> {
    // the state file's version; else what the live nodes run (a service that lost its
    // file must not take the network back to version 0); else the network file's version 0
    let initial = match crate::state::stored_version(&scenario, &options)? {
        Some(stored) => stored,
        None => {
            let initial =
                match adopt_running(session, network, &scenario, options.telemetry_hz).await {
                    Some(running) => running,
                    None => Versioned {
                        version: 0,
                        config: crate::validate::initial(&scenario, scheme)
                            .and_then(|c| c.with_telemetry_hz(options.telemetry_hz))
                            .map_err(StartError::from)?,
                    },
                };
            crate::state::persist(&initial, &options)?;
            initial
        }
    };
    let nodes = Arc::new(
        ZenohNodes::new(
            session,
            network,
            scenario.nodes(),
            Arc::new(initial.clone()),
        )
        .await?,
    );
    let state = ControlState::new(initial, Arc::clone(&nodes) as Arc<dyn Nodes>, options)?;
    Ok((state, nodes))
}

/// How long a starting service waits for the nodes to say which configuration they run.
const ADOPT_TIMEOUT: Duration = Duration::from_secs(2);

/// The configuration the live nodes run, asked of each node on `node/<k>/config` (it serves the
/// `NetworkConfig` it switched to; none under version 0): the one most of the answering nodes
/// run, byte for byte (the newer on a tie), so that one node answering with a lie cannot
/// take the numbering over; checked like a PATCH. `None` when no node runs anything but
/// version 0 (or nothing answers, or nothing answers validly). A configuration that gives no
/// telemetry rate runs the network file's, `file_telemetry_hz`.
pub async fn adopt_running(
    session: &Session,
    network: &str,
    scenario: &Arc<Scenario>,
    file_telemetry_hz: f64,
) -> Option<Versioned<ValidConfig>> {
    let keys = Keys::new(network);
    // one query per node: the router's ACL lets a query reach node k only on node k's own
    // key, so a wildcard query would reach none of them on a secured deployment
    let mut asks = tokio::task::JoinSet::new();
    for k in 1..=scenario.nodes() {
        let (session, key) = (session.clone(), keys.node_config(k));
        asks.spawn(async move {
            let replies = session.get(&key).timeout(ADOPT_TIMEOUT).await.ok()?;
            while let Ok(reply) = replies.recv_async().await {
                if let Ok(sample) = reply.into_result()
                    && sample.key_expr().as_str() == key
                {
                    return Some((k, sample.payload().to_bytes().into_owned()));
                }
            }
            None
        });
    }
    let mut answers: std::collections::BTreeMap<usize, Vec<u8>> = Default::default();
    while let Some(answer) = asks.join_next().await {
        if let Ok(Some((k, bytes))) = answer {
            answers.insert(k, bytes);
        }
    }
    let answered = answers.len();
    let mut groups: std::collections::HashMap<&[u8], usize> = Default::default();
    for bytes in answers.values() {
        *groups.entry(bytes.as_slice()).or_default() += 1;
    }
    let mut candidates: Vec<(usize, Versioned<ValidConfig>)> = groups
        .into_iter()
        .filter_map(
            |(bytes, count)| match decode_running(bytes, scenario, file_telemetry_hz) {
                Ok(v) => Some((count, v)),
                Err(e) => {
                    tracing::warn!("a node's running configuration is refused: {e}");
                    None
                }
            },
        )
        .collect();
    candidates.sort_by_key(|(count, v)| (*count, v.version));
    let (count, adopted) = candidates.pop()?;
    tracing::info!(
        version = adopted.version,
        scheme = %adopted.config.scheme(),
        nodes = count,
        answered,
        "no state file: adopted the configuration the live nodes run"
    );
    Some(adopted)
}

/// A node's `NetworkConfig` bytes as a version of this service: decoded and checked like a
/// configuration a node receives, the combination rule recovered from the matrix when one
/// rebuilds it exactly, then validated like a PATCH.
fn decode_running(
    bytes: &[u8],
    scenario: &Arc<Scenario>,
    file_telemetry_hz: f64,
) -> Result<Versioned<ValidConfig>, String> {
    let wire = diffusion_proto::WireConfig::decode(bytes).map_err(|e| e.to_string())?;
    let params = wire.params(&scenario.topology).map_err(|e| e.to_string())?;
    let config = crate::config::NetworkConfig {
        scheme: params.kind(),
        mu: params.mu().to_vec(),
        sigma: params.sigma().to_vec(),
        projection_std: params.projection_std(),
        combination: crate::config::Combination::infer(params.weights(), &scenario.topology),
        // a node that runs the file's rate got no rate from a control service
        telemetry_hz: wire.telemetry_hz.unwrap_or(file_telemetry_hz),
        resilience: params.resilience(),
    };
    let valid = crate::validate::validate(config, scenario).map_err(|e| e.to_string())?;
    Ok(Versioned {
        version: params.version(),
        config: valid,
    })
}

/// The whole control service: [`zenoh_state`], then the REST API on `listener` until
/// `shutdown` is cancelled (requests in flight finish; then the zenoh declarations go away).
/// What `diffusion control` and `diffusion run` call.
pub async fn serve_zenoh(
    session: &Session,
    network: &str,
    scenario: Arc<Scenario>,
    scheme: usize,
    options: ApiOptions,
    listener: TcpListener,
    shutdown: CancellationToken,
) -> Result<(), ServeError> {
    let (state, _nodes) = zenoh_state(session, network, scenario, scheme, options).await?;
    serve(listener, state, shutdown).await?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::validate;
    use diffusion_estimator::scheme::SchemeKind;

    proptest::proptest! {
        /// Whatever versions a node (or a forger on its key) reports, only one this service
        /// issued counts as applied, and a version never issued never does.
        #[test]
        fn only_issued_versions_count_as_applied(
            reports in proptest::collection::vec(proptest::prelude::any::<u64>(), 0..20),
            issued in 0u64..100,
        ) {
            let mut seen = Seen::default();
            for &v in &reports {
                seen.acknowledge(v, issued);
                proptest::prop_assert!(seen.acked.is_none_or(|a| a <= issued));
            }
            let honest = reports.iter().filter(|&&v| v <= issued).max();
            proptest::prop_assert_eq!(seen.acked, honest.copied());
            proptest::prop_assert!(!seen.has_applied(issued.saturating_add(1)));
        }
    }

    #[test]
    fn telemetry_that_cannot_be_trusted_is_named() {
        let ok = pb::Telemetry {
            sender: 1,
            seq: 10,
            estimate: vec![0.5, -2.0],
            msd: Some(0.1),
            ..Default::default()
        };
        assert_eq!(distrust(&ok), None);
        for (t, says) in [
            (
                pb::Telemetry {
                    estimate: vec![f64::NAN, 0.0],
                    ..ok.clone()
                },
                "non-finite",
            ),
            (
                pb::Telemetry {
                    msd: Some(-1.0),
                    ..ok.clone()
                },
                "impossible MSD",
            ),
            (
                pb::Telemetry {
                    msd: Some(f64::INFINITY),
                    ..ok.clone()
                },
                "impossible MSD",
            ),
            (
                pb::Telemetry {
                    estimate: vec![1e9, 0.0],
                    ..ok.clone()
                },
                "diverged or lying",
            ),
        ] {
            let why = distrust(&t).expect("distrusted");
            assert!(why.contains(says), "{why}");
        }
    }

    #[test]
    fn the_wire_form_carries_every_field() {
        let scenario = Arc::new(Scenario::paper_fig3());
        for (i, spec) in scenario.schemes.iter().enumerate() {
            let config = validate::initial(&scenario, i).unwrap();
            let v = Versioned { version: 7, config };
            let pb = to_proto(&v);
            assert_eq!(pb.version, 7);
            assert_eq!(pb.nodes, 7);
            assert_eq!(pb.mu, spec.mu);
            assert_eq!(pb.sigma, spec.sigma);
            assert_eq!(pb.projection_std, spec.projection_std);
            // the paper's matrix is symmetric: its 7 self weights and 9 links, of 49 entries
            assert!(pb.symmetric);
            assert_eq!(pb.self_weights.len() + pb.link_weights.len(), 16);
            let wire = diffusion_proto::WireConfig::try_from(pb.clone()).unwrap();
            let params = wire.params(&scenario.topology).unwrap();
            assert_eq!(params.weights().matrix(), v.config.weights().matrix());
            let decoded = pb::NetworkConfig::decode(&*pb.encode_to_vec()).unwrap();
            assert_eq!(decoded, pb);
        }
        use pb::scheme_config::Kind;
        let kind = |k| scheme_to_proto(k).kind.unwrap();
        assert_eq!(kind(SchemeKind::ReducedDim { r: 2 }), Kind::ReducedDim(2));
        assert_eq!(kind(SchemeKind::Full), Kind::Full(pb::Empty {}));
        assert_eq!(
            kind(SchemeKind::NoCooperation),
            Kind::NoCooperation(pb::Empty {})
        );
        assert_eq!(
            kind(SchemeKind::SingleBitSign),
            Kind::SingleBitSign(pb::Empty {})
        );
        assert_eq!(
            kind(SchemeKind::SingleBitProjection),
            Kind::SingleBitProjection(pb::Empty {})
        );
        assert_eq!(
            kind(SchemeKind::AdaptiveSingleBit),
            Kind::AdaptiveSingleBit(pb::Empty {})
        );
        assert_eq!(
            kind(SchemeKind::QuantizedDifferential { bits: 2 }),
            Kind::QuantizedDifferential(2)
        );
        assert_eq!(
            kind(SchemeKind::PartialDiffusion { coords: 1 }),
            Kind::PartialDiffusion(1)
        );
        assert_eq!(
            kind(SchemeKind::BatchedSingleBit { batch: 4 }),
            Kind::BatchedSingleBit(4)
        );
        for k in [
            SchemeKind::AdaptiveSingleBit,
            SchemeKind::QuantizedDifferential { bits: 16 },
            SchemeKind::PartialDiffusion { coords: 6 },
            SchemeKind::BatchedSingleBit { batch: 1024 },
        ] {
            assert_eq!(
                diffusion_proto::scheme_kind(&scheme_to_proto(k)).unwrap(),
                k
            );
        }
    }

    #[test]
    fn network_names_must_fit_in_a_key_expression() {
        assert!(check_network("paper").is_ok());
        assert!(check_network("paper-fig3_v1.2").is_ok());
        for bad in ["", "a/b", "a*", "x$y", "q?", "h#"] {
            let e = check_network(bad).unwrap_err().to_string();
            assert!(e.contains("cannot be used"), "{bad}: {e}");
        }
    }
}
