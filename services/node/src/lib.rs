//! # diffusion-node
//!
//! The async shell around [`NodeCore`]: it moves bytes and time, nothing else. Each node has
//! its own zenoh session and, under the key-expression prefix `diffusion/<network>/`:
//!
//! | key | what |
//! |---|---|
//! | `node/<k>/update` | publishes its compressed updates ([`WireUpdate`]) |
//! | `node/<k>/state` | queryable: its replica snapshot at a given `seq` (resync) |
//! | `node/<k>/telemetry` | publishes its telemetry after every iteration |
//! | `alive/<k>` | liveliness token while it runs |
//!
//! Node ids `k` are 1-based on the wire. This first version runs **lockstep**: round `t` waits
//! until every neighbour's update `t` arrived or the round times out; a neighbour whose update
//! is missing or out of order is resynced from its `state` queryable before combining, so a
//! lost packet never leaves a replica wrong. With the same seed a lockstep run reproduces the
//! simulator's trial exactly.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::sync::atomic::{AtomicU64, Ordering as AtomicOrdering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use diffusion_estimator::Scenario;
use diffusion_estimator::node::{NodeCore, NodeCounters};
use diffusion_proto::{Snapshot, WireUpdate, pb};
use prost::Message;
use thiserror::Error;
use tokio_util::sync::CancellationToken;
use tracing::{debug, warn};
use zenoh::Session;

/// What can stop a node.
#[derive(Debug, Error)]
pub enum NodeError {
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("neighbours {missing:?} did not come alive within {waited:?}")]
    NeighboursAbsent {
        missing: Vec<usize>,
        waited: Duration,
    },
}

fn zenoh_err(e: impl std::fmt::Display) -> NodeError {
    NodeError::Zenoh(e.to_string())
}

/// The key expressions of one network.
#[derive(Debug, Clone)]
pub struct Keys {
    prefix: String,
}

impl Keys {
    pub fn new(network: &str) -> Self {
        Self {
            prefix: format!("diffusion/{network}"),
        }
    }
    /// `k` is the 1-based node id.
    pub fn update(&self, k: usize) -> String {
        format!("{}/node/{k}/update", self.prefix)
    }
    pub fn state(&self, k: usize) -> String {
        format!("{}/node/{k}/state", self.prefix)
    }
    pub fn telemetry(&self, k: usize) -> String {
        format!("{}/node/{k}/telemetry", self.prefix)
    }
    pub fn alive(&self, k: usize) -> String {
        format!("{}/alive/{k}", self.prefix)
    }
}

/// How one node runs.
#[derive(Debug, Clone)]
pub struct NodeSpec {
    pub network: String,
    pub scenario: Arc<Scenario>,
    /// Index of the scheme in the scenario.
    pub scheme: usize,
    /// 0-based node index.
    pub index: usize,
    pub seed: u64,
    pub iterations: u64,
    /// How long a lockstep round waits for the neighbours' updates.
    pub round_timeout: Duration,
    /// How long to wait for every neighbour to come alive before starting.
    pub startup_timeout: Duration,
    /// Fault injection: the fraction of this node's updates not published (chosen by a hash
    /// of the node id and the iteration, so a run is repeatable). 0 in production.
    pub drop_fraction: f64,
}

/// Whether fault injection drops the update of node `id` at iteration `t`.
fn dropped(id: usize, t: u64, fraction: f64) -> bool {
    if fraction <= 0.0 {
        return false;
    }
    // SplitMix64 of (id, t): a well-mixed, repeatable coin.
    let mut z =
        (id as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ t.wrapping_add(0x632B_E59B_D9B4_E019);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    ((z >> 11) as f64 / (1u64 << 53) as f64) < fraction
}

/// What a node reports when it stops.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeReport {
    pub index: usize,
    pub iterations: u64,
    pub estimate: Vec<f64>,
    pub msd: f64,
    pub counters: NodeCounters,
}

/// Snapshots a node keeps for resync queries (the last rounds).
const SNAPSHOT_HISTORY: usize = 64;

/// Updates buffered between zenoh's callbacks and the node loop; when full, further updates
/// are dropped (counted) and the affected neighbours resync.
const UPDATE_QUEUE: usize = 1024;

/// How long a lockstep round waits for the updates themselves before asking the missing
/// neighbours' state queryables.
const RESYNC_GRACE: Duration = Duration::from_millis(20);

type History = Arc<Mutex<VecDeque<Snapshot>>>;

/// Runs one node in lockstep until `spec.iterations` or `shutdown`.
pub async fn run_lockstep(
    session: &Session,
    spec: NodeSpec,
    shutdown: CancellationToken,
) -> Result<NodeReport, NodeError> {
    let keys = Keys::new(&spec.network);
    let id = spec.index + 1;
    let mut core = NodeCore::new(&spec.scenario, spec.scheme, spec.index, spec.seed);
    let neighbours: Vec<usize> = if spec.scenario.schemes[spec.scheme].kind.cooperates() {
        spec.scenario.topology.neighbours(spec.index).to_vec()
    } else {
        Vec::new()
    };
    let config_version = 0;

    // Declarations first, the liveliness token last: a neighbour that sees the token can rely
    // on our subscriber and queryable being there.
    // One subscriber per neighbour. Their callbacks never block zenoh: updates go into a
    // bounded channel (full: the update is dropped and counted, and the round resyncs that
    // neighbour from its state), telemetry only raises the neighbour's last reported round.
    let (tx, mut rx) = tokio::sync::mpsc::channel::<Vec<u8>>(UPDATE_QUEUE);
    let overflow = Arc::new(AtomicU64::new(0));
    let reported: Arc<Vec<AtomicU64>> =
        Arc::new(neighbours.iter().map(|_| AtomicU64::new(0)).collect());
    let mut subscribers = Vec::new();
    for (slot, &k) in neighbours.iter().enumerate() {
        let (tx, overflow) = (tx.clone(), overflow.clone());
        subscribers.push(
            session
                .declare_subscriber(keys.update(k + 1))
                .callback(move |sample| {
                    if tx
                        .try_send(sample.payload().to_bytes().into_owned())
                        .is_err()
                    {
                        overflow.fetch_add(1, AtomicOrdering::Relaxed);
                    }
                })
                .await
                .map_err(zenoh_err)?,
        );
        let reported = reported.clone();
        subscribers.push(
            session
                .declare_subscriber(keys.telemetry(k + 1))
                .callback(move |sample| {
                    if let Ok(t) = pb::Telemetry::decode(&*sample.payload().to_bytes()) {
                        reported[slot].fetch_max(t.seq, AtomicOrdering::Relaxed);
                    }
                })
                .await
                .map_err(zenoh_err)?,
        );
    }
    drop(tx);
    let publisher = session
        .declare_publisher(keys.update(id))
        .await
        .map_err(zenoh_err)?;
    let telemetry = session
        .declare_publisher(keys.telemetry(id))
        .await
        .map_err(zenoh_err)?;
    let history: History = Arc::new(Mutex::new(VecDeque::with_capacity(SNAPSHOT_HISTORY)));
    let queryable = session
        .declare_queryable(keys.state(id))
        .await
        .map_err(zenoh_err)?;
    let serve = {
        let history = history.clone();
        let shutdown = shutdown.clone();
        let key = keys.state(id);
        tokio::spawn(async move {
            loop {
                let query = tokio::select! {
                    _ = shutdown.cancelled() => break,
                    q = queryable.recv_async() => match q { Ok(q) => q, Err(_) => break },
                };
                let wanted: Option<u64> =
                    query.parameters().get("seq").and_then(|s| s.parse().ok());
                let snapshot = {
                    let h = history.lock().unwrap_or_else(|e| e.into_inner());
                    match wanted {
                        Some(seq) => h.iter().find(|s| s.seq == seq).cloned(),
                        None => h.back().cloned(),
                    }
                };
                if let Some(s) = snapshot
                    && let Err(e) = query.reply(key.as_str(), s.encode_to_vec()).await
                {
                    debug!("state reply failed: {e}");
                }
            }
        })
    };
    let _token = session
        .liveliness()
        .declare_token(keys.alive(id))
        .await
        .map_err(zenoh_err)?;
    wait_for_neighbours(session, &keys, &neighbours, spec.startup_timeout).await?;

    // Updates that arrived ahead of their round.
    let mut early: HashMap<usize, BTreeMap<u64, WireUpdate>> = HashMap::new();
    let mut done = 0;
    let mut encoded_bytes_sent = 0u64;
    for t in 1..=spec.iterations {
        if shutdown.is_cancelled() {
            break;
        }
        let (seq, payload) = core.adapt_and_encode();
        debug_assert_eq!(seq, t);
        {
            let (s, replica) = core.snapshot();
            let mut h = history.lock().unwrap_or_else(|e| e.into_inner());
            if h.len() == SNAPSHOT_HISTORY {
                h.pop_front();
            }
            h.push_back(Snapshot {
                sender: id as u32,
                seq: s,
                config_version,
                replica,
            });
        }
        let update = WireUpdate {
            sender: id as u32,
            seq,
            config_version,
            payload,
        };
        let bytes = update.encode_to_vec();
        if !dropped(id, t, spec.drop_fraction) {
            encoded_bytes_sent += bytes.len() as u64;
            publisher.put(bytes).await.map_err(zenoh_err)?;
        }

        // Collect the neighbours' updates of round t.
        let mut missing: Vec<usize> = neighbours.clone();
        for &k in &neighbours {
            if let Some(u) = early.get_mut(&k).and_then(|m| m.remove(&t)) {
                let _ = core.receive(k, u.seq, &u.payload);
                missing.retain(|&x| x != k);
            }
        }
        // Wait a short grace for the updates themselves; whoever is still missing then is
        // fetched from its state queryable, which answers as soon as that neighbour has done
        // round t (a lost update and a slow neighbour end the same way, exactly).
        let start = tokio::time::Instant::now();
        let deadline = start + spec.round_timeout;
        let grace = start + RESYNC_GRACE.min(spec.round_timeout);
        while !missing.is_empty() {
            let sample = tokio::select! {
                _ = shutdown.cancelled() => break,
                _ = tokio::time::sleep_until(grace) => break,
                s = rx.recv() => match s { Some(s) => s, None => break },
            };
            let update = match WireUpdate::decode(&sample) {
                Ok(u) => u,
                Err(e) => {
                    warn!("node {id}: malformed update dropped: {e}");
                    continue;
                }
            };
            let from = update.sender as usize - 1;
            if !neighbours.contains(&from) {
                continue;
            }
            match update.seq.cmp(&t) {
                std::cmp::Ordering::Equal => {
                    let _ = core.receive(from, update.seq, &update.payload);
                    missing.retain(|&x| x != from);
                }
                std::cmp::Ordering::Greater => {
                    early.entry(from).or_default().insert(update.seq, update);
                }
                std::cmp::Ordering::Less => {}
            }
        }
        // Whoever is missing or out of order gets its replica from its state queryable.
        let mut behind: Vec<usize> = core.needs_resync().collect();
        behind.extend(missing.iter().copied());
        behind.sort_unstable();
        behind.dedup();
        for k in behind {
            let left = deadline.saturating_duration_since(tokio::time::Instant::now());
            match fetch_state(session, &keys, k, t, left).await {
                Some(s) => {
                    let _ = core.apply_snapshot(k, s.seq, &s.replica);
                }
                None => warn!(
                    "node {id}: no state of node {} for round {t}: its replica stays behind",
                    k + 1
                ),
            }
        }
        core.combine();
        let c = core.counters();
        let msg = pb::Telemetry {
            sender: id as u32,
            seq: t,
            config_version,
            estimate: core.estimate().to_vec(),
            msd: Some(core.msd()),
            squared_error: core.squared_error(),
            payload_bits_sent: c.payload_bits_sent,
            encoded_bytes_sent,
            updates_received: c.updates_received,
            updates_dropped: c.updates_dropped + overflow.load(AtomicOrdering::Relaxed),
            updates_rejected: c.updates_rejected,
            resyncs: c.resyncs,
        };
        telemetry
            .put(msg.encode_to_vec())
            .await
            .map_err(zenoh_err)?;
        done = t;
    }
    // Keep serving resync queries until every neighbour has reported its last round (their
    // telemetry), so a slower neighbour can still resync from us; bounded by the round timeout.
    let linger = tokio::time::Instant::now() + spec.round_timeout;
    while reported
        .iter()
        .any(|r| r.load(AtomicOrdering::Relaxed) < done)
        && tokio::time::Instant::now() < linger
    {
        tokio::select! {
            _ = shutdown.cancelled() => break,
            _ = tokio::time::sleep(Duration::from_millis(5)) => {}
        }
    }
    drop(subscribers);
    serve.abort();
    Ok(NodeReport {
        index: spec.index,
        iterations: done,
        estimate: core.estimate().to_vec(),
        msd: core.msd(),
        counters: core.counters(),
    })
}

/// Waits until every neighbour's liveliness token is visible.
async fn wait_for_neighbours(
    session: &Session,
    keys: &Keys,
    neighbours: &[usize],
    timeout: Duration,
) -> Result<(), NodeError> {
    let start = tokio::time::Instant::now();
    loop {
        let mut missing = Vec::new();
        for &k in neighbours {
            let replies = session
                .liveliness()
                .get(keys.alive(k + 1))
                .await
                .map_err(zenoh_err)?;
            let mut alive = false;
            while let Ok(reply) = replies.recv_async().await {
                alive |= reply.result().is_ok();
            }
            if !alive {
                missing.push(k + 1);
            }
        }
        if missing.is_empty() {
            return Ok(());
        }
        if start.elapsed() > timeout {
            return Err(NodeError::NeighboursAbsent {
                missing,
                waited: timeout,
            });
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Asks neighbour `k` (0-based) for its replica snapshot at `seq`.
async fn fetch_state(
    session: &Session,
    keys: &Keys,
    k: usize,
    seq: u64,
    timeout: Duration,
) -> Option<Snapshot> {
    let selector = format!("{}?seq={seq}", keys.state(k + 1));
    let deadline = tokio::time::Instant::now() + timeout;
    while tokio::time::Instant::now() < deadline {
        if let Ok(replies) = session.get(&selector).timeout(timeout).await {
            while let Ok(reply) = replies.recv_async().await {
                if let Ok(sample) = reply.into_result()
                    && let Ok(s) = Snapshot::decode(&sample.payload().to_bytes())
                    && s.seq == seq
                {
                    return Some(s);
                }
            }
        }
        // the neighbour has not reached round `seq` yet
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    None
}
