//! What an outside subscriber to `diffusion/<network>/**` receives of each node: every message
//! payload byte, by kind, and the iterations they paid for.
//!
//! Why a subscriber and not the nodes' own counters: the wire budget is what the LAN carries,
//! and a report that says "1 payload bit" while the node publishes 130 bytes of telemetry per
//! iteration is the lie this measures. Iterations come from the node's own telemetry: between
//! two reports of node `k` at iterations `a < b`, the bytes received from `k` after the first
//! and up to the second are what it published for iterations `a + 1..=b`.

use std::sync::{Arc, Mutex};

use diffusion_node::Keys;
use diffusion_proto::{WireUpdate, pb};
use prost::Message;
use zenoh::Session;
use zenoh::pubsub::Subscriber;

use crate::{HarnessError, zenoh_err};

/// Bytes received from one node, by kind (totals since the counter was declared).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Bytes {
    /// Update messages, keyframes included.
    pub updates: u64,
    /// The keyframe part of those updates.
    pub keyframes: u64,
    pub telemetry: u64,
    pub acks: u64,
    /// Anything else under the node's keys (samples fed to it by another process, say).
    pub other: u64,
}

impl Bytes {
    pub fn total(&self) -> u64 {
        self.updates + self.telemetry + self.acks + self.other
    }

    fn minus(&self, b: &Bytes) -> Bytes {
        Bytes {
            updates: self.updates - b.updates,
            keyframes: self.keyframes - b.keyframes,
            telemetry: self.telemetry - b.telemetry,
            acks: self.acks - b.acks,
            other: self.other - b.other,
        }
    }
}

/// One node's bytes per iteration between its first and last report seen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NodeWire {
    /// 1-based.
    pub id: usize,
    /// Iterations between the two reports.
    pub iterations: u64,
    /// Bytes received for them.
    pub bytes: Bytes,
    /// The node's own count of what it published for them (its reports' `encoded_bytes_sent`,
    /// `telemetry_bytes_sent` and `ack_bytes_sent`), to compare.
    pub reported: u64,
}

impl NodeWire {
    pub fn per_iteration(&self, bytes: u64) -> f64 {
        bytes as f64 / self.iterations.max(1) as f64
    }

    /// Every byte received per iteration.
    pub fn total_per_iteration(&self) -> f64 {
        self.per_iteration(self.bytes.total())
    }
}

#[derive(Debug, Clone, Copy)]
struct Mark {
    seq: u64,
    bytes: Bytes,
    reported: u64,
}

#[derive(Debug, Default, Clone)]
struct Node {
    bytes: Bytes,
    first: Option<Mark>,
    last: Option<Mark>,
}

#[derive(Debug, Default)]
struct Counts {
    nodes: Vec<Node>,
    /// Bytes under the prefix but not under a node's key (the control service's `config`).
    outside_nodes: u64,
}

/// A subscriber to every key of one network (see the module docs).
pub struct WireCounter {
    counts: Arc<Mutex<Counts>>,
    _subscriber: Subscriber<()>,
}

fn lock(c: &Mutex<Counts>) -> std::sync::MutexGuard<'_, Counts> {
    c.lock().unwrap_or_else(|e| e.into_inner())
}

impl WireCounter {
    /// Counts what `session` receives under `keys`' prefix for nodes `1..=nodes`.
    pub async fn declare(
        session: &Session,
        keys: &Keys,
        nodes: usize,
    ) -> Result<Self, HarnessError> {
        let counts = Arc::new(Mutex::new(Counts {
            nodes: vec![Node::default(); nodes],
            outside_nodes: 0,
        }));
        let subscriber = {
            let (counts, keys) = (counts.clone(), keys.clone());
            session
                .declare_subscriber(format!("{}/**", keys.prefix()))
                .callback(move |sample| {
                    let key = sample.key_expr().as_str();
                    let payload = sample.payload().to_bytes();
                    let len = payload.len() as u64;
                    let mut c = lock(&counts);
                    let Some(node) = keys
                        .node_id(key)
                        .and_then(|k| k.checked_sub(1))
                        .and_then(|i| c.nodes.get_mut(i))
                    else {
                        c.outside_nodes += len;
                        return;
                    };
                    match key.rsplit('/').next() {
                        Some("update") => {
                            node.bytes.updates += len;
                            if let Ok(mut u) = WireUpdate::decode(&payload)
                                && u.keyframe.take().is_some()
                            {
                                let without = u.encode_to_vec().len() as u64;
                                node.bytes.keyframes += len.saturating_sub(without);
                            }
                        }
                        Some("telemetry") => {
                            node.bytes.telemetry += len;
                            if let Ok(t) = pb::Telemetry::decode(&*payload) {
                                let mark = Mark {
                                    seq: t.seq,
                                    bytes: node.bytes,
                                    reported: t.encoded_bytes_sent
                                        + t.telemetry_bytes_sent
                                        + t.ack_bytes_sent,
                                };
                                if node.first.is_none() {
                                    node.first = Some(mark);
                                }
                                if node.last.is_none_or(|l| mark.seq > l.seq) {
                                    node.last = Some(mark);
                                }
                            }
                        }
                        Some("ack") => node.bytes.acks += len,
                        _ => node.bytes.other += len,
                    }
                })
                .await
                .map_err(zenoh_err)?
        };
        Ok(Self {
            counts,
            _subscriber: subscriber,
        })
    }

    /// Each node that reported twice so far: its bytes per iteration since its first report.
    pub fn nodes(&self) -> Vec<NodeWire> {
        let c = lock(&self.counts);
        c.nodes
            .iter()
            .enumerate()
            .filter_map(|(i, n)| {
                let (a, b) = (n.first?, n.last?);
                (b.seq > a.seq).then(|| NodeWire {
                    id: i + 1,
                    iterations: b.seq - a.seq,
                    bytes: b.bytes.minus(&a.bytes),
                    reported: b.reported.saturating_sub(a.reported),
                })
            })
            .collect()
    }

    /// Bytes under the network's prefix that are no node's (the control service's).
    pub fn outside_nodes(&self) -> u64 {
        lock(&self.counts).outside_nodes
    }
}
