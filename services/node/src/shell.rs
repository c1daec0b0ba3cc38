//! What both modes do around the core: turn received bytes into core calls (with fault
//! injection, keyframes and malformed-message accounting), follow the neighbours' liveliness,
//! build update and telemetry messages.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use diffusion_estimator::node::{NodeCore, ReceiveError};
use diffusion_estimator::scheme::Payload;
use diffusion_proto::{WireUpdate, pb};
use tokio::time::Instant;
use tracing::{info, warn};

use crate::faults::Faults;
use crate::inspect::{Inspection, Inspector, ReplicaState};
use crate::links::Links;

/// Updates a node holds per neighbour while that neighbour's replica waits for a resync.
const PENDING: usize = 256;

/// The node's own state beside the core.
pub(crate) struct Shell {
    pub core: NodeCore,
    pub links: Links,
    pub faults: Arc<Faults>,
    pub config_version: u64,
    pub keyframe_every: u64,
    pub encoded_bytes_sent: u64,
    /// Messages that did not decode (counted as rejected in telemetry).
    pub malformed: u64,
    /// Observations the core refused (wrong dimension, not finite).
    pub bad_samples: u64,
    /// Per neighbour slot: arrivals of its liveliness token seen so far.
    seen_arrivals: Vec<u64>,
    /// Per neighbour slot: when we last heard from it.
    pub last_heard: Vec<Instant>,
    /// Per neighbour slot: updates held while its replica is behind.
    pub pending: Vec<BTreeMap<u64, WireUpdate>>,
    /// Answers in-process inspection requests between steps.
    pub inspector: Option<Arc<Inspector>>,
}

impl Shell {
    pub fn new(core: NodeCore, links: Links, faults: Arc<Faults>, keyframe_every: u64) -> Self {
        let n = links.neighbours.len();
        Self {
            core,
            links,
            faults,
            config_version: 0,
            keyframe_every,
            encoded_bytes_sent: 0,
            malformed: 0,
            bad_samples: 0,
            seen_arrivals: vec![0; n],
            last_heard: vec![Instant::now(); n],
            pending: vec![BTreeMap::new(); n],
            inspector: None,
        }
    }

    /// Answers pending inspection requests (one atomic load when there are none).
    pub fn serve_inspection(&self) {
        let Some(inspector) = &self.inspector else {
            return;
        };
        inspector.serve(|| Inspection {
            index: self.core.index(),
            iteration: self.core.iteration(),
            own: self.core.snapshot(),
            replicas: self
                .links
                .neighbours
                .iter()
                .map(|&k| ReplicaState {
                    neighbour: k,
                    applied: self.core.applied(k).unwrap_or(0),
                    behind: self.core.is_behind(k),
                    live: self.core.is_live(k),
                    replica: self
                        .core
                        .replica(k)
                        .map(<[f64]>::to_vec)
                        .unwrap_or_default(),
                })
                .collect(),
        });
    }

    fn slot(&self, k: usize) -> Option<usize> {
        self.links.neighbours.iter().position(|&n| n == k)
    }

    /// Follows liveliness: a neighbour whose token went away (or, when `stale_after` is set,
    /// that has not been heard of for that long) is left out of the combination and the
    /// weights renormalize; one whose token came back after a restart is expected from
    /// update 1 again.
    pub fn refresh_presence(&mut self, stale_after: Option<Duration>) {
        let now = Instant::now();
        for slot in 0..self.links.neighbours.len() {
            let k = self.links.neighbours[slot];
            let arrivals = self.links.presence[slot].arrivals.load(Ordering::Relaxed);
            if arrivals > self.seen_arrivals[slot] {
                if self.seen_arrivals[slot] > 0 {
                    info!("node {}: neighbour {} restarted", self.links.id, k + 1);
                    self.core.rejoin(k);
                    self.pending[slot].clear();
                }
                self.seen_arrivals[slot] = arrivals;
                self.last_heard[slot] = now;
            }
            let fresh = stale_after.is_none_or(|d| now.duration_since(self.last_heard[slot]) < d);
            let live = self.links.alive(slot) && fresh;
            if live != self.core.is_live(k) {
                info!(
                    "node {}: neighbour {} is {}",
                    self.links.id,
                    k + 1,
                    if live {
                        "back"
                    } else {
                        "gone: weights renormalized"
                    }
                );
                self.core.set_live(k, live);
            }
        }
    }

    /// Decodes received bytes; `None` (counted) when malformed or not from a neighbour, or
    /// lost to fault injection.
    pub fn accept(&mut self, bytes: &[u8]) -> Option<(usize, WireUpdate)> {
        let update = match WireUpdate::decode(bytes) {
            Ok(u) => u,
            Err(e) => {
                self.malformed += 1;
                warn!("node {}: malformed update dropped: {e}", self.links.id);
                return None;
            }
        };
        let from = update.sender as usize - 1;
        let slot = self.slot(from)?;
        if self.faults.drops(from, self.core.index(), update.seq) {
            return None;
        }
        self.last_heard[slot] = Instant::now();
        Some((slot, update))
    }

    /// Applies an update of neighbour slot `slot` in sequence order. While the replica is
    /// behind, updates are held (a keyframe, or the resync answer, releases them).
    pub fn deliver(&mut self, slot: usize, update: WireUpdate) {
        let from = self.links.neighbours[slot];
        if self.core.is_behind(from) {
            if let Some(kf) = &update.keyframe
                && self
                    .core
                    .apply_snapshot_at(from, update.seq, update.config_version, kf)
                    .is_ok()
            {
                self.release(slot, update.seq);
            } else {
                let pending = &mut self.pending[slot];
                pending.insert(update.seq, update);
                if pending.len() > PENDING {
                    pending.pop_first();
                }
            }
            return;
        }
        match self
            .core
            .receive_at(from, update.seq, update.config_version, &update.payload)
        {
            Err(ReceiveError::Gap { .. }) => {
                if let Some(kf) = &update.keyframe
                    && self
                        .core
                        .apply_snapshot_at(from, update.seq, update.config_version, kf)
                        .is_ok()
                {
                    self.release(slot, update.seq);
                } else {
                    self.pending[slot].insert(update.seq, update);
                }
            }
            Err(ReceiveError::Rejected { reason, .. }) => {
                warn!(
                    "node {}: update {} of node {} refused: {reason}",
                    self.links.id,
                    update.seq,
                    from + 1
                );
            }
            Err(ReceiveError::UnknownVersion { version, .. }) => {
                // encoded under a configuration this node has not received yet: held until
                // the next resync of that neighbour (which carries its version)
                warn!(
                    "node {}: update {} of node {} is of unknown configuration {version}: held",
                    self.links.id,
                    update.seq,
                    from + 1
                );
                let pending = &mut self.pending[slot];
                pending.insert(update.seq, update);
                if pending.len() > PENDING {
                    pending.pop_first();
                }
            }
            Ok(()) | Err(ReceiveError::Stale { .. }) | Err(ReceiveError::NotANeighbour(_)) => {}
        }
    }

    /// Applies a resync snapshot of neighbour `k` (made under configuration `version`) if its
    /// replica is behind it.
    pub fn resynced(&mut self, k: usize, seq: u64, version: u64, replica: &[f64]) {
        let Some(slot) = self.slot(k) else { return };
        let newer = self.core.applied(k).is_some_and(|a| seq > a);
        if (self.core.is_behind(k) || newer)
            && self
                .core
                .apply_snapshot_at(k, seq, version, replica)
                .is_ok()
        {
            self.release(slot, seq);
        }
    }

    /// After a snapshot at `seq`: the held updates after it, in order.
    fn release(&mut self, slot: usize, seq: u64) {
        let from = self.links.neighbours[slot];
        let held = std::mem::take(&mut self.pending[slot]);
        for (s, u) in held.into_iter().filter(|(s, _)| *s > seq) {
            if self.core.is_behind(from) {
                self.pending[slot].insert(s, u);
            } else {
                let _ = self.core.receive_at(from, s, u.config_version, &u.payload);
            }
        }
    }

    /// Records the snapshot after our update `seq` and publishes the update (with a keyframe
    /// every `keyframe_every` updates of a stateful scheme).
    pub async fn send(&mut self, seq: u64, payload: Payload) -> Result<(), crate::NodeError> {
        let (s, replica) = self.core.snapshot();
        debug_assert_eq!(s, seq);
        let keyframe = (self.keyframe_every > 0
            && self.core.stateful()
            && seq.is_multiple_of(self.keyframe_every))
        .then(|| replica.clone());
        self.links.record(seq, self.config_version, replica);
        if !self.core.cooperates() {
            return Ok(());
        }
        let update = WireUpdate {
            sender: self.links.id as u32,
            seq,
            config_version: self.config_version,
            payload,
            keyframe,
        };
        let bytes = update.encode_to_vec();
        self.encoded_bytes_sent += bytes.len() as u64;
        self.links.publish_update(bytes).await
    }

    pub fn telemetry(&self) -> pb::Telemetry {
        let c = self.core.counters();
        pb::Telemetry {
            sender: self.links.id as u32,
            seq: self.core.iteration(),
            config_version: self.config_version,
            estimate: self.core.estimate().to_vec(),
            msd: self.core.msd(),
            squared_error: self.core.squared_error(),
            payload_bits_sent: c.payload_bits_sent,
            encoded_bytes_sent: self.encoded_bytes_sent,
            updates_received: c.updates_received,
            updates_dropped: c.updates_dropped
                + self.links.updates_overflow.load(Ordering::Relaxed),
            updates_rejected: c.updates_rejected + self.malformed,
            resyncs: c.resyncs,
        }
    }

    pub fn report(&self) -> crate::NodeReport {
        crate::NodeReport {
            index: self.core.index(),
            iterations: self.core.iteration(),
            estimate: self.core.estimate().to_vec(),
            msd: self.core.msd(),
            counters: self.core.counters(),
            malformed: self.malformed,
            bad_samples: self.bad_samples + self.links.samples_overflow.load(Ordering::Relaxed),
            encoded_bytes_sent: self.encoded_bytes_sent,
        }
    }
}
