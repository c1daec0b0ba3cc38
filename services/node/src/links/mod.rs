//! Everything a node declares on its zenoh session, and the few async helpers both modes use.
//!
//! Declarations come first and the liveliness token last, so a neighbour that sees the token
//! can rely on our subscribers and queryable being there. Zenoh callbacks never block the
//! session: updates and samples go into bounded queues (full: the message is dropped and
//! counted; a dropped update is a gap, repaired by a resync), and liveliness and telemetry only
//! update atomics the node loop reads.
//!
//! Here: the declarations and what the loop calls on them. `history`: the snapshots kept for
//! resync queries; `serve`: the `state` and `config` queryables; `queries`: what the node asks
//! of others (a neighbour's snapshot, whether it is rejoining, the current configuration).

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use diffusion_proto::{Snapshot, pb};
use prost::Message;
use tokio::sync::mpsc;
use tokio::task::JoinHandle;
use zenoh::Session;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::sample::SampleKind;

use crate::{NodeError, zenoh_err};
use diffusion_proto::Keys;

mod history;
mod queries;
mod serve;

use history::{Recorded, SNAPSHOT_HISTORY, record};
pub(crate) use queries::{fetch_config, fetch_state, latest_rounds, latest_snapshots};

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
        let recorded_notify = Arc::new(tokio::sync::Notify::new());
        let serve = serve::state(
            session,
            &keys,
            id,
            serve::StateServed {
                history: history.clone(),
                sent: sent.clone(),
                presence: presence.clone(),
                neighbours: neighbours.clone(),
                recorded: recorded_notify.clone(),
            },
        )
        .await?;
        let running_config: Arc<Mutex<Option<Vec<u8>>>> = Arc::new(Mutex::new(None));
        let serve_config =
            serve::running_config(session, &keys, id, running_config.clone(), sent.clone()).await?;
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
