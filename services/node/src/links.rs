//! Everything a node declares on its zenoh session, and the few async helpers both modes use.
//!
//! Declarations come first and the liveliness token last, so a neighbour that sees the token
//! can rely on our subscribers and queryable being there. Zenoh callbacks never block the
//! session: updates and samples go into bounded queues (full: the message is dropped and
//! counted; a dropped update is a gap, repaired by a resync), and liveliness and telemetry only
//! update atomics the node loop reads.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use diffusion_proto::{Snapshot, pb};
use prost::Message;
use tokio::sync::mpsc;
use tokio::task::JoinHandle;
use tracing::debug;
use zenoh::Session;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::sample::SampleKind;

use crate::{NodeError, zenoh_err};
use diffusion_proto::Keys;

/// Distinct snapshots a node keeps for resync queries (the last states; the iterations a
/// batched node holds its bits share the state of its last batch, so one entry covers them).
pub(crate) const SNAPSHOT_HISTORY: usize = 64;

/// One state of the replica, from iteration `snapshot.seq` to `last` (the same state and
/// version throughout).
#[derive(Debug, Clone)]
struct Recorded {
    snapshot: Snapshot,
    last: u64,
}

impl Recorded {
    /// The snapshot as of iteration `seq` (within `snapshot.seq..=last`).
    fn at(&self, seq: u64) -> Snapshot {
        Snapshot {
            seq,
            ..self.snapshot.clone()
        }
    }
}

/// Adds the snapshot of the next iteration to `history`: it extends the last entry when the
/// state and version are unchanged, else it is a new entry (the oldest goes beyond
/// [`SNAPSHOT_HISTORY`]).
fn record(history: &mut VecDeque<Recorded>, snapshot: Snapshot) {
    if let Some(last) = history.back_mut()
        && last.last + 1 == snapshot.seq
        && last.snapshot.config_version == snapshot.config_version
        && last.snapshot.replica == snapshot.replica
    {
        last.last = snapshot.seq;
        return;
    }
    if history.len() == SNAPSHOT_HISTORY {
        history.pop_front();
    }
    history.push_back(Recorded {
        last: snapshot.seq,
        snapshot,
    });
}

/// The snapshot as of iteration `seq` if `history` still has it, or the latest (`None`).
fn recorded(history: &VecDeque<Recorded>, seq: Option<u64>) -> Option<Snapshot> {
    match seq {
        Some(seq) => history
            .iter()
            .find(|r| (r.snapshot.seq..=r.last).contains(&seq))
            .map(|r| r.at(seq)),
        None => history.back().map(|r| r.at(r.last)),
    }
}

/// The latest iteration `history` holds (0: none).
fn latest(history: &VecDeque<Recorded>) -> u64 {
    history.back().map_or(0, |r| r.last)
}

/// How far ahead of this node's latest iteration a `state?seq=` query may ask and still be
/// held until the state exists (a lockstep neighbour asks for the round it is in, which this
/// node is about to finish); farther is no neighbour's honest question and gets no answer.
const PARK_AHEAD: u64 = 64;

/// Queries held at once, and for how long (the requester's own timeout ends its wait
/// earlier; the oldest held goes first when full).
const PARKED: usize = 64;
const PARK_FOR: Duration = Duration::from_secs(2);

/// A `state?seq=` query for an iteration this node has not done yet, answered when it has.
struct Parked {
    seq: u64,
    query: zenoh::query::Query,
    until: tokio::time::Instant,
}

/// Messages buffered between zenoh's callbacks and the node loop (updates, samples).
pub(crate) const QUEUE: usize = 1024;

/// What the liveliness subscriber knows of one neighbour.
#[derive(Debug, Default)]
pub(crate) struct Presence {
    /// Its token is present.
    pub alive: AtomicBool,
    /// How many times its token appeared: more than once means it restarted.
    pub arrivals: AtomicU64,
    /// How many times its token went away: a node that starts while its neighbours saw it
    /// leave is rejoining a running network (see [`latest_rounds`]).
    pub departures: AtomicU64,
}

/// What a neighbour's telemetry tells besides its iteration.
#[derive(Debug, Default)]
pub(crate) struct Heard {
    /// Telemetry messages received from it.
    pub reports: AtomicU64,
    /// The configuration version its latest telemetry names.
    pub version: AtomicU64,
}

/// Message payload bytes a node put on the network besides its updates (totals since start).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SentBytes {
    /// Telemetry reports published.
    pub telemetry: u64,
    /// Configuration acknowledgements published.
    pub acks: u64,
    /// Answers on its queryables: state snapshots (resync) and its running configuration.
    pub replies: u64,
}

#[derive(Debug, Default)]
struct SentCounters {
    telemetry: AtomicU64,
    /// Telemetry reports published (a count).
    reports: AtomicU64,
    acks: AtomicU64,
    replies: AtomicU64,
}

/// A bounded queue fed by a zenoh callback; `overflow` counts what did not fit.
struct Inbox {
    rx: mpsc::Receiver<Vec<u8>>,
    overflow: Arc<AtomicU64>,
}

/// Configuration messages buffered for the node loop. The control service republishes a
/// version until it is acknowledged, so one dropped here (queue full) comes again.
pub(crate) const CONFIG_QUEUE: usize = 16;

/// The receiving ends of a node's queues, owned by its loop.
pub(crate) struct Queues {
    /// `(neighbour slot, bytes)`: the slot of the key the update arrived on, so that a message
    /// naming another sender than its key is refused.
    pub updates: mpsc::Receiver<(usize, Vec<u8>)>,
    /// With the `samples` source.
    pub samples: Option<mpsc::Receiver<Vec<u8>>>,
    /// `NetworkConfig` messages published by the control service.
    pub configs: mpsc::Receiver<Vec<u8>>,
}

/// The declarations of one node.
pub(crate) struct Links {
    pub keys: Keys,
    /// 1-based id.
    pub id: usize,
    /// 0-based neighbour indices.
    pub neighbours: Vec<usize>,
    /// Updates that did not fit in the queue.
    pub updates_overflow: Arc<AtomicU64>,
    /// Samples that did not fit in the queue.
    pub samples_overflow: Arc<AtomicU64>,
    /// Per neighbour slot: the last iteration its telemetry reported.
    pub reported: Arc<Vec<AtomicU64>>,
    /// Per neighbour slot: what its telemetry says besides (a batched neighbour is heard of
    /// through it between its batches).
    pub heard: Arc<Vec<Heard>>,
    /// Per neighbour slot.
    pub presence: Arc<Vec<Presence>>,
    /// Configuration messages that did not fit in the queue.
    pub configs_overflow: Arc<AtomicU64>,
    publisher: Publisher<'static>,
    telemetry: Publisher<'static>,
    acks: Publisher<'static>,
    history: Arc<Mutex<VecDeque<Recorded>>>,
    /// Told when `history` gains an iteration: held state queries may be answered.
    recorded: Arc<tokio::sync::Notify>,
    sent: Arc<SentCounters>,
    serve: JoinHandle<()>,
    /// The `NetworkConfig` bytes of the version this node runs (none under version 0, the
    /// network file's), served on `node/<k>/config`.
    running_config: Arc<Mutex<Option<Vec<u8>>>>,
    serve_config: JoinHandle<()>,
    _token: LivelinessToken,
    _subscribers: Vec<Subscriber<()>>,
}

impl Drop for Links {
    fn drop(&mut self) {
        self.serve.abort();
        self.serve_config.abort();
    }
}

async fn inbox(
    session: &Session,
    key: String,
    capacity: usize,
) -> Result<(Inbox, Subscriber<()>), NodeError> {
    {
        let (tx, rx) = mpsc::channel::<Vec<u8>>(capacity);
        let overflow = Arc::new(AtomicU64::new(0));
        let counter = overflow.clone();
        let subscriber = session
            .declare_subscriber(key)
            .callback(move |sample| {
                if tx
                    .try_send(sample.payload().to_bytes().into_owned())
                    .is_err()
                {
                    counter.fetch_add(1, Ordering::Relaxed);
                }
            })
            .await
            .map_err(zenoh_err)?;
        Ok((Inbox { rx, overflow }, subscriber))
    }
}

impl Links {
    pub async fn declare(
        session: &Session,
        keys: Keys,
        index: usize,
        neighbours: Vec<usize>,
        with_samples: bool,
    ) -> Result<(Self, Queues), NodeError> {
        let id = index + 1;
        let mut subscribers = Vec::new();
        // One update subscriber per neighbour, all into one queue, tagged with the slot.
        let (tx, rx) = mpsc::channel::<(usize, Vec<u8>)>(QUEUE);
        let overflow = Arc::new(AtomicU64::new(0));
        let reported: Arc<Vec<AtomicU64>> =
            Arc::new(neighbours.iter().map(|_| AtomicU64::new(0)).collect());
        let heard: Arc<Vec<Heard>> =
            Arc::new(neighbours.iter().map(|_| Heard::default()).collect());
        for (slot, &k) in neighbours.iter().enumerate() {
            let (tx, overflow) = (tx.clone(), overflow.clone());
            subscribers.push(
                session
                    .declare_subscriber(keys.update(k + 1))
                    .callback(move |sample| {
                        if tx
                            .try_send((slot, sample.payload().to_bytes().into_owned()))
                            .is_err()
                        {
                            overflow.fetch_add(1, Ordering::Relaxed);
                        }
                    })
                    .await
                    .map_err(zenoh_err)?,
            );
            let (reported, heard) = (reported.clone(), heard.clone());
            subscribers.push(
                session
                    .declare_subscriber(keys.telemetry(k + 1))
                    .callback(move |sample| {
                        // a report naming another node than its key's is not this neighbour's
                        if let Ok(t) = pb::Telemetry::decode(&*sample.payload().to_bytes())
                            && t.sender as usize == k + 1
                        {
                            reported[slot].fetch_max(t.seq, Ordering::Relaxed);
                            heard[slot]
                                .version
                                .store(t.config_version, Ordering::Relaxed);
                            heard[slot].reports.fetch_add(1, Ordering::Relaxed);
                        }
                    })
                    .await
                    .map_err(zenoh_err)?,
            );
        }
        drop(tx);
        let (samples, samples_overflow) = if with_samples {
            let (inbox, subscriber) = inbox(session, keys.samples(id), QUEUE).await?;
            subscribers.push(subscriber);
            (Some(inbox.rx), inbox.overflow)
        } else {
            (None, Arc::new(AtomicU64::new(0)))
        };
        let (configs, subscriber) = inbox(session, keys.config(), CONFIG_QUEUE).await?;
        subscribers.push(subscriber);
        // Liveliness of the neighbours, with the tokens already present (history).
        let presence: Arc<Vec<Presence>> =
            Arc::new(neighbours.iter().map(|_| Presence::default()).collect());
        {
            let (presence, keys, neighbours) = (presence.clone(), keys.clone(), neighbours.clone());
            subscribers.push(
                session
                    .liveliness()
                    .declare_subscriber(keys.all_alive())
                    .history(true)
                    .callback(move |sample| {
                        let Some(k) = keys.alive_id(sample.key_expr().as_str()) else {
                            return;
                        };
                        let Some(slot) = neighbours.iter().position(|&n| n + 1 == k) else {
                            return;
                        };
                        let p = &presence[slot];
                        match sample.kind() {
                            // an arrival is a token that was gone and is back (a restart):
                            // through a router the same token can be announced again while
                            // present, which is no restart
                            SampleKind::Put => {
                                if !p.alive.swap(true, Ordering::Relaxed) {
                                    p.arrivals.fetch_add(1, Ordering::Relaxed);
                                }
                            }
                            SampleKind::Delete => {
                                if p.alive.swap(false, Ordering::Relaxed) {
                                    p.departures.fetch_add(1, Ordering::Relaxed);
                                }
                            }
                        }
                    })
                    .await
                    .map_err(zenoh_err)?,
            );
        }
        let publisher = session
            .declare_publisher(keys.update(id))
            .await
            .map_err(zenoh_err)?;
        let telemetry = session
            .declare_publisher(keys.telemetry(id))
            .await
            .map_err(zenoh_err)?;
        let acks = session
            .declare_publisher(keys.ack(id))
            .await
            .map_err(zenoh_err)?;
        let history = Arc::new(Mutex::new(VecDeque::with_capacity(SNAPSHOT_HISTORY)));
        let sent = Arc::new(SentCounters::default());
        let queryable = session
            .declare_queryable(keys.state(id))
            .await
            .map_err(zenoh_err)?;
        let recorded_notify = Arc::new(tokio::sync::Notify::new());
        let serve = {
            let (history, sent) = (history.clone(), sent.clone());
            let (presence, neighbours) = (presence.clone(), neighbours.clone());
            let notify = recorded_notify.clone();
            let key = keys.state(id);
            tokio::spawn(async move {
                let reply = |query: zenoh::query::Query, s: Snapshot| {
                    let (key, sent) = (key.clone(), sent.clone());
                    async move {
                        let bytes = s.encode_to_vec();
                        let len = bytes.len() as u64;
                        match query.reply(key.as_str(), bytes).await {
                            Ok(()) => {
                                sent.replies.fetch_add(len, Ordering::Relaxed);
                            }
                            Err(e) => debug!("state reply failed: {e}"),
                        }
                    }
                };
                let mut parked: VecDeque<Parked> = VecDeque::new();
                loop {
                    let next_expiry = parked.iter().map(|p| p.until).min();
                    tokio::select! {
                        query = queryable.recv_async() => {
                            let Ok(query) = query else { break };
                            let wanted: Option<u64> =
                                query.parameters().get("seq").and_then(|s| s.parse().ok());
                            // `?rejoin=j`: neighbour j starting asks whether it restarted;
                            // only a node that saw j's token go away answers (with its latest
                            // snapshot)
                            if let Some(j) = query.parameters().get("rejoin") {
                                let left = j
                                    .parse::<usize>()
                                    .ok()
                                    .and_then(|j| neighbours.iter().position(|&n| n + 1 == j))
                                    .is_some_and(|slot| {
                                        presence[slot].departures.load(Ordering::Relaxed) > 0
                                    });
                                if !left {
                                    continue;
                                }
                            }
                            let (snapshot, last) = {
                                let h = history.lock().unwrap_or_else(|e| e.into_inner());
                                (recorded(&h, wanted), latest(&h))
                            };
                            match (snapshot, wanted) {
                                (Some(s), _) => reply(query, s).await,
                                // not done yet: held until it is (no polling by the asker)
                                (None, Some(seq))
                                    if seq > last && seq - last <= PARK_AHEAD =>
                                {
                                    if parked.len() == PARKED {
                                        parked.pop_front();
                                    }
                                    parked.push_back(Parked {
                                        seq,
                                        query,
                                        until: tokio::time::Instant::now() + PARK_FOR,
                                    });
                                }
                                _ => {}
                            }
                        }
                        _ = notify.notified(), if !parked.is_empty() => {
                            let ready: Vec<(Parked, Option<Snapshot>)> = {
                                let h = history.lock().unwrap_or_else(|e| e.into_inner());
                                let last = latest(&h);
                                let (ready, waiting): (Vec<Parked>, Vec<Parked>) =
                                    parked.drain(..).partition(|p| p.seq <= last);
                                parked.extend(waiting);
                                ready
                                    .into_iter()
                                    .map(|p| {
                                        let s = recorded(&h, Some(p.seq));
                                        (p, s)
                                    })
                                    .collect()
                            };
                            for (p, s) in ready {
                                if let Some(s) = s {
                                    reply(p.query, s).await;
                                }
                            }
                        }
                        _ = tokio::time::sleep_until(
                            next_expiry.unwrap_or_else(tokio::time::Instant::now)
                        ), if next_expiry.is_some() => {
                            let now = tokio::time::Instant::now();
                            parked.retain(|p| p.until > now);
                        }
                    }
                }
            })
        };
        let running_config: Arc<Mutex<Option<Vec<u8>>>> = Arc::new(Mutex::new(None));
        let config_queryable = session
            .declare_queryable(keys.node_config(id))
            .await
            .map_err(zenoh_err)?;
        let serve_config = {
            let (running, sent) = (running_config.clone(), sent.clone());
            let key = keys.node_config(id);
            tokio::spawn(async move {
                while let Ok(query) = config_queryable.recv_async().await {
                    let bytes = running.lock().unwrap_or_else(|e| e.into_inner()).clone();
                    if let Some(bytes) = bytes {
                        let len = bytes.len() as u64;
                        match query.reply(key.as_str(), bytes).await {
                            Ok(()) => {
                                sent.replies.fetch_add(len, Ordering::Relaxed);
                            }
                            Err(e) => debug!("config reply failed: {e}"),
                        }
                    }
                }
            })
        };
        let token = session
            .liveliness()
            .declare_token(keys.alive(id))
            .await
            .map_err(zenoh_err)?;
        let links = Self {
            keys,
            id,
            neighbours,
            updates_overflow: overflow,
            samples_overflow,
            reported,
            heard,
            presence,
            configs_overflow: configs.overflow,
            publisher,
            telemetry,
            acks,
            history,
            recorded: recorded_notify,
            sent,
            serve,
            running_config,
            serve_config,
            _token: token,
            _subscribers: subscribers,
        };
        Ok((
            links,
            Queues {
                updates: rx,
                samples,
                configs: configs.rx,
            },
        ))
    }

    /// Remembers the replica after our iteration `seq`, for resync queries (an unchanged
    /// state extends the last entry).
    pub fn record(&self, seq: u64, config_version: u64, replica: Vec<f64>) {
        let mut h = self.history.lock().unwrap_or_else(|e| e.into_inner());
        record(
            &mut h,
            Snapshot {
                sender: self.id as u32,
                seq,
                config_version,
                replica,
            },
        );
        drop(h);
        self.recorded.notify_one();
    }

    pub async fn publish_update(&self, bytes: Vec<u8>) -> Result<(), NodeError> {
        self.publisher.put(bytes).await.map_err(zenoh_err)
    }

    pub async fn publish_telemetry(&self, msg: &pb::Telemetry) -> Result<(), NodeError> {
        let bytes = msg.encode_to_vec();
        let len = bytes.len() as u64;
        self.telemetry.put(bytes).await.map_err(zenoh_err)?;
        self.sent.telemetry.fetch_add(len, Ordering::Relaxed);
        self.sent.reports.fetch_add(1, Ordering::Relaxed);
        Ok(())
    }

    /// What this node published besides its updates, so far.
    pub fn sent(&self) -> SentBytes {
        SentBytes {
            telemetry: self.sent.telemetry.load(Ordering::Relaxed),
            acks: self.sent.acks.load(Ordering::Relaxed),
            replies: self.sent.replies.load(Ordering::Relaxed),
        }
    }

    /// Telemetry reports published so far.
    pub fn reports_sent(&self) -> u64 {
        self.sent.reports.load(Ordering::Relaxed)
    }

    /// The configuration this node now runs, as received (served on `node/<k>/config`).
    pub fn set_running_config(&self, bytes: Vec<u8>) {
        *self
            .running_config
            .lock()
            .unwrap_or_else(|e| e.into_inner()) = Some(bytes);
    }

    /// Tells the control service that this node runs configuration `version` since its
    /// iteration `seq`.
    pub async fn publish_ack(&self, version: u64, seq: u64) -> Result<(), NodeError> {
        let ack = pb::ConfigAck {
            node: self.id as u32,
            version,
            seq,
        };
        let bytes = ack.encode_to_vec();
        let len = bytes.len() as u64;
        self.acks.put(bytes).await.map_err(zenoh_err)?;
        self.sent.acks.fetch_add(len, Ordering::Relaxed);
        Ok(())
    }

    /// Whether neighbour slot `slot` has its liveliness token.
    pub fn alive(&self, slot: usize) -> bool {
        self.presence[slot].alive.load(Ordering::Relaxed)
    }

    /// A test of [`alive`](Self::alive) for slot `slot` that a task can own.
    pub fn alive_probe(&self, slot: usize) -> impl Fn() -> bool + Send + 'static {
        let presence = self.presence.clone();
        move || presence[slot].alive.load(Ordering::Relaxed)
    }

    /// Waits until every neighbour's liveliness token is visible; the ids still missing at
    /// the timeout otherwise.
    pub async fn wait_for_neighbours(&self, timeout: Duration) -> Result<(), Vec<usize>> {
        let deadline = tokio::time::Instant::now() + timeout;
        loop {
            let missing: Vec<usize> = (0..self.neighbours.len())
                .filter(|&slot| !self.alive(slot))
                .map(|slot| self.neighbours[slot] + 1)
                .collect();
            if missing.is_empty() {
                return Ok(());
            }
            if tokio::time::Instant::now() >= deadline {
                return Err(missing);
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }
}

/// Asks neighbour `k` (0-based) for its replica snapshot: at exactly `seq` (lockstep: the
/// neighbour holds the query until it has done round `seq` and answers then, so nobody polls;
/// asked again only if a query ended unanswered; free-running: the seq of the newest update
/// held from it), or its latest (`None`: nothing held). Every reply is looked at (no consolidation:
/// another queryable on the same key must not hide the real one); only a snapshot that names
/// `k` and, when asked for, exactly `seq` is taken, so an answer cannot move the replica past
/// what its sender was heard to send. Gives up when `alive` turns false (the neighbour's
/// liveliness token went away: it will not get there).
pub(crate) async fn fetch_state(
    session: &Session,
    keys: &Keys,
    k: usize,
    seq: Option<u64>,
    timeout: Duration,
    alive: impl Fn() -> bool,
) -> Option<Snapshot> {
    let selector = match seq {
        Some(seq) => format!("{}?seq={seq}", keys.state(k + 1)),
        None => keys.state(k + 1),
    };
    let deadline = tokio::time::Instant::now() + timeout;
    loop {
        let left = deadline.saturating_duration_since(tokio::time::Instant::now());
        if left.is_zero() || !alive() {
            return None;
        }
        if let Some(s) = query_snapshot(session, &selector, k, seq, left).await {
            return Some(s);
        }
        // unanswered: the neighbour held the query longer than it holds any, or is an older
        // node that does not hold them
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
}

/// One query of `selector` (a `state` key of neighbour `k`, 0-based): the first reply that
/// decodes, names `k` and, when `seq` is given, is exactly at `seq`. Every reply is looked at
/// (no consolidation: another queryable on the same key must not hide the real one).
async fn query_snapshot(
    session: &Session,
    selector: &str,
    k: usize,
    seq: Option<u64>,
    timeout: Duration,
) -> Option<Snapshot> {
    let replies = session
        .get(selector)
        .consolidation(zenoh::query::ConsolidationMode::None)
        .timeout(timeout)
        .await
        .ok()?;
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.into_result()
            && let Ok(s) = Snapshot::decode(&sample.payload().to_bytes())
            && s.sender as usize == k + 1
            && seq.is_none_or(|seq| s.seq == seq)
        {
            return Some(s);
        }
    }
    None
}

/// Node `me` (1-based) starting: the latest rounds of those of its neighbours `ks` (0-based)
/// that saw it leave before (`state?rejoin=<me>`: a neighbour answers with its latest
/// snapshot only if it saw `me`'s liveliness token go away, so at a network's first start
/// nobody answers), one query each, all at once, within `timeout`. Empty: `me` is not
/// rejoining a running network.
pub(crate) async fn latest_rounds(
    session: &Session,
    keys: &Keys,
    me: usize,
    ks: &[usize],
    timeout: Duration,
) -> Vec<u64> {
    let mut queries = tokio::task::JoinSet::new();
    for &k in ks {
        let (session, key) = (
            session.clone(),
            format!("{}?rejoin={me}", keys.state(k + 1)),
        );
        queries.spawn(async move {
            query_snapshot(&session, &key, k, None, timeout)
                .await
                .map(|s| s.seq)
        });
    }
    queries.join_all().await.into_iter().flatten().collect()
}

/// Asks the control service for the current configuration (`None` when none answers within
/// `timeout`, e.g. no control service is running: the node keeps the one it started with).
pub(crate) async fn fetch_config(
    session: &Session,
    keys: &Keys,
    timeout: Duration,
) -> Option<Vec<u8>> {
    let replies = session
        .get(keys.config())
        .timeout(timeout)
        .await
        .map_err(|e| debug!("config query failed: {e}"))
        .ok()?;
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.into_result() {
            return Some(sample.payload().to_bytes().into_owned());
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn snapshot(seq: u64, version: u64, x: f64) -> Snapshot {
        Snapshot {
            sender: 1,
            seq,
            config_version: version,
            replica: vec![x, -x],
        }
    }

    /// A batched node's held iterations share its last batch's state: one entry covers them,
    /// so a resync query for any of them is answered long after 64 iterations, and a changed
    /// state or version starts a new entry.
    #[test]
    fn unchanged_states_share_one_entry() {
        let mut h = VecDeque::new();
        for t in 1..=1000 {
            // a new state every 100 iterations
            record(&mut h, snapshot(t, 0, (t / 100) as f64));
        }
        assert_eq!(h.len(), 11);
        let s = recorded(&h, Some(150)).expect("still there");
        assert_eq!((s.seq, s.replica[0]), (150, 1.0));
        let s = recorded(&h, None).expect("latest");
        assert_eq!((s.seq, s.replica[0]), (1000, 10.0));
        assert!(recorded(&h, Some(1001)).is_none());
        // same state, new version: a new entry
        record(&mut h, snapshot(1001, 1, 10.0));
        assert_eq!(h.len(), 12);
        assert_eq!(recorded(&h, Some(1001)).map(|s| s.config_version), Some(1));
        assert_eq!(recorded(&h, Some(1000)).map(|s| s.config_version), Some(0));
        // a changing state: one entry per iteration, the oldest evicted beyond the bound
        for t in 1002..1002 + SNAPSHOT_HISTORY as u64 {
            record(&mut h, snapshot(t, 1, t as f64));
        }
        assert_eq!(h.len(), SNAPSHOT_HISTORY);
        assert!(recorded(&h, Some(1001)).is_none());
        assert!(recorded(&h, Some(1002)).is_some());
    }
}
