//! What both modes do around the core: turn received bytes into core calls (with fault
//! injection, keyframes and malformed-message accounting), follow the neighbours' liveliness,
//! build update and telemetry messages.

use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use diffusion_estimator::Scenario;
use diffusion_estimator::node::{Delivered, NodeCore, ReceiveError};
use diffusion_estimator::scheme::{Payload, SchemeKind};
use diffusion_estimator::stability;
use diffusion_proto::{WireConfig, WireUpdate, pb};
use tokio::time::Instant;
use tracing::info;

use crate::faults::Faults;
use crate::inspect::{Inspection, Inspector, ReplicaState};
use crate::links::Links;
use crate::reporting::Reporting;
use crate::warnings::Warnings;

/// How many iterations an unpaced node may run ahead of a live neighbour's last update it
/// applied ([`Shell::holds_back`]): enough to keep both busy, far below the update queue's
/// bound, so that a fast node waits instead of flooding a slow one.
pub(crate) const AHEAD: u64 = 16;

/// How long a starting node waits for the control service's current configuration.
const CONFIG_FETCH: Duration = Duration::from_secs(1);

/// Updates a node holds per neighbour while that neighbour's replica waits for a resync.
const PENDING: usize = 256;

/// Configuration messages kept between their arrival and the switch to them.
const RECEIVED_CONFIGS: usize = 4;

/// The node's own state beside the core.
pub(crate) struct Shell {
    pub core: NodeCore,
    pub links: Links,
    pub faults: Arc<Faults>,
    /// The graph and data model, for checking configurations from the control service.
    scenario: Arc<Scenario>,
    /// The newest configuration version received and added to the core; the node switches to
    /// it at its next iteration boundary.
    wanted_version: u64,
    /// `(version, NetworkConfig bytes, telemetry rate)` of the versions received and not yet
    /// run (bounded).
    received_configs: VecDeque<(u64, Vec<u8>, Option<f64>)>,
    /// The telemetry rate of version 0 (the network file's).
    file_telemetry_hz: f64,
    /// When the next telemetry report goes, and the MSD trace since the last one.
    reporting: Reporting,
    /// Configuration messages refused (malformed, or not fitting this node).
    pub bad_configs: u64,
    pub keyframe_every: u64,
    pub encoded_bytes_sent: u64,
    /// Messages that did not decode (counted as rejected in telemetry).
    pub malformed: u64,
    /// Updates whose `sender` is not the node of the key they arrived on, or that carry more
    /// values than this network's schemes ever send (counted as rejected in telemetry).
    pub forged: u64,
    /// Observations the core refused (wrong dimension, not finite).
    pub bad_samples: u64,
    /// Per neighbour slot: arrivals of its liveliness token seen so far.
    seen_arrivals: Vec<u64>,
    /// Per neighbour slot: when we last heard from it (an update; for a batched neighbour,
    /// which publishes updates only at its batch ends, its telemetry too).
    pub last_heard: Vec<Instant>,
    /// Per neighbour slot: the telemetry messages of it seen so far.
    seen_reports: Vec<u64>,
    /// Per neighbour slot: updates held while its replica is behind.
    pub pending: Vec<BTreeMap<u64, WireUpdate>>,
    /// Per neighbour slot: it restarted and has sent nothing since (it joins a lockstep
    /// network at the round the network is at, so its past updates are not waited for).
    joining: Vec<bool>,
    /// Lockstep rounds that ended without a live neighbour's update or state.
    pub rounds_timed_out: u64,
    /// Answers in-process inspection requests between steps.
    pub inspector: Option<Arc<Inspector>>,
    /// Told the node's progress every iteration.
    pub progress: Option<Arc<crate::Progress>>,
    /// Refused input is said once per neighbour and kind per interval.
    pub warnings: Warnings,
}

impl Shell {
    pub fn new(
        core: NodeCore,
        links: Links,
        scenario: Arc<Scenario>,
        faults: Arc<Faults>,
        keyframe_every: u64,
        telemetry_hz: f64,
    ) -> Self {
        let n = links.neighbours.len();
        Self {
            wanted_version: core.config_version(),
            received_configs: VecDeque::with_capacity(RECEIVED_CONFIGS),
            file_telemetry_hz: telemetry_hz,
            reporting: Reporting::new(telemetry_hz, std::time::Instant::now()),
            core,
            links,
            faults,
            scenario,
            bad_configs: 0,
            keyframe_every,
            encoded_bytes_sent: 0,
            malformed: 0,
            forged: 0,
            bad_samples: 0,
            seen_arrivals: vec![0; n],
            last_heard: vec![Instant::now(); n],
            seen_reports: vec![0; n],
            pending: vec![BTreeMap::new(); n],
            joining: vec![false; n],
            rounds_timed_out: 0,
            inspector: None,
            progress: None,
            warnings: Warnings::default(),
        }
    }

    /// While fault injection freezes this node: waits (`false` once `shutdown` fires).
    pub async fn wait_while_frozen(&self, shutdown: &tokio_util::sync::CancellationToken) -> bool {
        let me = self.core.index();
        while self.faults.is_frozen(me) {
            tokio::select! {
                _ = shutdown.cancelled() => return false,
                _ = tokio::time::sleep(Duration::from_millis(10)) => {}
            }
        }
        true
    }

    /// After an iteration: tells the in-process watchers ([`crate::Progress`]).
    pub fn note_progress(&self) {
        if let Some(p) = &self.progress {
            p.set(
                self.core.iteration(),
                self.core.config_version(),
                self.core.msd(),
            );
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
                    replica: self.core.replica_state(k).unwrap_or_default(),
                })
                .collect(),
        });
    }

    /// Whether a lockstep round waits for neighbour slot `slot`'s update of round `t`: it is
    /// counted live (liveliness, as of the last [`refresh_presence`](Self::refresh_presence)),
    /// its scheme sends at `t`, its replica is not already past `t` (a rejoined neighbour's
    /// first snapshot may be ahead of this node's round), and it is not a restarted neighbour
    /// whose replica holds nothing of its new life yet (it starts at the round the network is
    /// at, not at `t`).
    pub fn waits_for(&self, slot: usize, t: u64) -> bool {
        let k = self.links.neighbours[slot];
        self.links.alive(slot)
            && self.core.is_live(k)
            && !self.joining[slot]
            && self.core.applied(k).is_none_or(|a| a < t)
            && self.core.expects_update(k, t)
    }

    /// Unpaced free-running (back-pressure instead of loss): whether iteration `t` must wait
    /// for a neighbour that is live, linked and not rejoining, whose last update applied is
    /// more than [`AHEAD`] iterations (plus its sending period) behind. The slowest node never
    /// waits, so nobody does forever; a neighbour that falls silent stops counting once it is
    /// stale ([`Self::refresh_presence`]).
    pub fn holds_back(&self, t: u64) -> bool {
        let me = self.core.index();
        (0..self.links.neighbours.len()).any(|slot| {
            let k = self.links.neighbours[slot];
            let period = self.core.replica_kind(k).map_or(1, SchemeKind::send_period);
            self.links.alive(slot)
                && self.core.is_live(k)
                && !self.joining[slot]
                && !self.faults.is_cut(k, me)
                && self
                    .core
                    .applied(k)
                    .is_some_and(|a| a.saturating_add(AHEAD + period) < t)
        })
    }

    /// Whether neighbour slot `slot` restarted and its replica holds nothing of its new life
    /// yet.
    pub fn is_joining(&self, slot: usize) -> bool {
        self.joining[slot]
    }

    fn slot(&self, k: usize) -> Option<usize> {
        self.links.neighbours.iter().position(|&n| n == k)
    }

    /// Follows liveliness: a neighbour whose token went away (or, when `stale_after` is set,
    /// that has not been heard of for that long) is left out of the combination and the
    /// weights renormalize; one whose token came back after a restart is expected from
    /// update 1 again (or from the round it joins a lockstep network at), and counts again
    /// once an update of it arrived.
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
                    self.joining[slot] = true;
                }
                self.seen_arrivals[slot] = arrivals;
                self.last_heard[slot] = now;
            }
            // a neighbour that batches its updates (by its replica, or by the version its
            // telemetry names: it may just have switched) is heard of through its telemetry
            // too, unless fault injection cuts the link (a partition cuts everything)
            let heard = &self.links.heard[slot];
            let reports = heard.reports.load(Ordering::Relaxed);
            if reports != self.seen_reports[slot] {
                self.seen_reports[slot] = reports;
                let version = heard.version.load(Ordering::Relaxed);
                let batched = self
                    .core
                    .replica_kind(k)
                    .is_some_and(SchemeKind::holds_updates)
                    || self
                        .core
                        .version_kind(version)
                        .is_some_and(SchemeKind::holds_updates);
                if batched && !self.faults.is_cut(self.core.index(), k) {
                    self.last_heard[slot] = now;
                }
            }
            let fresh = stale_after.is_none_or(|d| now.duration_since(self.last_heard[slot]) < d);
            // a restarted neighbour counts again once its replica holds something of its new
            // life (an update applied, or its snapshot): until then it is the reset one
            if self.joining[slot]
                && self.core.applied(k).is_some_and(|a| a > 0)
                && !self.core.is_behind(k)
            {
                self.joining[slot] = false;
            }
            let live = self.links.alive(slot) && fresh && !self.joining[slot];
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

    /// Decodes bytes received on the update key of neighbour slot `slot`; `None` (counted)
    /// when malformed, when the update names another sender than that key's (a forgery), when
    /// it carries more values than any scheme of this dimension sends, or when lost to fault
    /// injection.
    pub fn accept(&mut self, slot: usize, bytes: &[u8]) -> Option<WireUpdate> {
        let id = self.links.id;
        let from = *self.links.neighbours.get(slot)?;
        let update = match WireUpdate::decode(bytes) {
            Ok(u) => u,
            Err(e) => {
                self.malformed += 1;
                self.warnings.warn(Some(slot), "malformed", || {
                    format!(
                        "node {id}: malformed update on node {}'s key dropped: {e}",
                        from + 1
                    )
                });
                return None;
            }
        };
        if update.sender as usize != from + 1 {
            self.forged += 1;
            self.warnings.warn(Some(slot), "forged sender", || {
                format!(
                    "node {id}: update naming sender {} on node {}'s key refused",
                    update.sender,
                    from + 1
                )
            });
            return None;
        }
        // a replica's whole state is at most 3m values (the adaptive schemes); a payload at most m
        let m = self.core.dimension();
        let oversize = update.payload.values_len() > m
            || update.keyframe.as_ref().is_some_and(|k| k.len() > 3 * m);
        if oversize {
            self.forged += 1;
            self.warnings.warn(Some(slot), "oversize", || {
                format!(
                    "node {id}: update of node {} with more values than dimension {m} allows refused",
                    from + 1
                )
            });
            return None;
        }
        if self.faults.drops(from, self.core.index(), update.seq) {
            return None;
        }
        self.last_heard[slot] = Instant::now();
        Some(update)
    }

    /// Applies an update of neighbour slot `slot` in sequence order, with its keyframe
    /// ([`NodeCore::deliver`]). While the replica is behind, updates are held (a keyframe, or
    /// the resync answer, releases them).
    pub fn deliver(&mut self, slot: usize, update: WireUpdate) {
        let from = self.links.neighbours[slot];
        let id = self.links.id;
        match self.core.deliver(
            from,
            update.seq,
            update.config_version,
            &update.payload,
            update.keyframe.as_deref(),
        ) {
            Ok(Delivered::Applied) => {}
            Ok(Delivered::Resynced | Delivered::Repaired) => self.release(slot, update.seq),
            Err(ReceiveError::Gap { .. }) => self.hold(slot, update),
            Err(ReceiveError::Rejected { reason, .. }) => {
                self.warnings.warn(Some(slot), "refused", || {
                    format!(
                        "node {id}: update {} of node {} refused: {reason}",
                        update.seq,
                        from + 1
                    )
                });
            }
            Err(e @ ReceiveError::Implausible { .. }) => {
                self.warnings
                    .warn(Some(slot), "implausible", || format!("node {id}: {e}"));
            }
            Err(ReceiveError::UnknownVersion { version, .. }) => {
                // encoded under a configuration this node has not received yet: held until
                // that configuration arrives (or the next resync of that neighbour)
                self.warnings.warn(Some(slot), "unknown version", || {
                    format!(
                        "node {id}: updates of node {} are of configuration {version}, unknown here: held until it arrives",
                        from + 1
                    )
                });
                self.hold(slot, update);
            }
            Err(ReceiveError::Stale { .. }) | Err(ReceiveError::NotANeighbour(_)) => {}
        }
    }

    /// Holds an update of slot `slot` until its replica is repaired, at most [`PENDING`] (the
    /// oldest go first).
    fn hold(&mut self, slot: usize, update: WireUpdate) {
        let pending = &mut self.pending[slot];
        pending.insert(update.seq, update);
        if pending.len() > PENDING {
            pending.pop_first();
        }
    }

    /// The seq to resync neighbour slot `slot` at: that of the newest update held from it (its
    /// sender recorded the snapshot before publishing it, and the held ones after it are
    /// released), or `None` (its latest) when nothing is held.
    pub fn resync_seq(&self, slot: usize) -> Option<u64> {
        self.pending
            .get(slot)
            .and_then(|p| p.last_key_value())
            .map(|(&seq, _)| seq)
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

    /// Takes a `NetworkConfig` from the control service: checked against this node's graph,
    /// then for stability in the mean and the mean square by the same function as a REST change
    /// ([`stability::check`]), then added to the core (which refuses a version implausibly far
    /// ahead), so neighbours' updates of that version decode and the held ones are applied now;
    /// a newer version than the one running is switched to at the next iteration boundary
    /// ([`switch_if_due`](Self::switch_if_due)). A version not newer is a no-op. A refused one
    /// is counted and logged (rate-limited); nothing changes.
    pub fn on_config(&mut self, bytes: &[u8]) {
        let id = self.links.id;
        let decoded = WireConfig::decode(bytes)
            .and_then(|c| Ok((c.params(&self.scenario.topology)?, c.telemetry_hz)));
        let (params, telemetry_hz) = match decoded {
            Ok(p) => p,
            Err(e) => {
                self.bad_configs += 1;
                self.warnings.warn(None, "config", || {
                    format!("node {id}: configuration refused: {e}")
                });
                return;
            }
        };
        let version = params.version();
        if self.core.knows_version(version) && version <= self.wanted_version {
            return;
        }
        if let Err(e) = stability::check(params.weights(), &self.scenario.data, &params.spec()) {
            self.bad_configs += 1;
            self.warnings.warn(None, "config", || {
                format!("node {id}: configuration {version} refused: {e}")
            });
            return;
        }
        if let Err(e) = self.core.add_config(&params) {
            self.bad_configs += 1;
            self.warnings.warn(None, "config", || {
                format!("node {id}: configuration {version} refused: {e}")
            });
            return;
        }
        info!(
            "node {id}: configuration {version} received ({}, mu {})",
            params.kind(),
            params.mu()[self.core.index()]
        );
        // kept (bounded) until the node runs it: then served to a control service that lost
        // its state
        if self.received_configs.len() >= RECEIVED_CONFIGS {
            self.received_configs.pop_front();
        }
        self.received_configs
            .push_back((version, bytes.to_vec(), telemetry_hz));
        if version > self.wanted_version {
            self.wanted_version = version;
        }
        self.retry_held();
    }

    /// Before the first iteration (once the links are up): the control service's current
    /// configuration, if one runs, and whatever came on `configs` meanwhile. A restarted node
    /// thus starts under the version the others run; a fetch that gets no answer is repaired
    /// by the control service's reconciliation.
    pub async fn start_config(
        &mut self,
        session: &zenoh::Session,
        configs: &mut tokio::sync::mpsc::Receiver<Vec<u8>>,
    ) -> Result<(), crate::NodeError> {
        if let Some(bytes) =
            crate::links::fetch_config(session, &self.links.keys, CONFIG_FETCH).await
        {
            self.on_config(&bytes);
        }
        while let Ok(bytes) = configs.try_recv() {
            self.on_config(&bytes);
        }
        self.switch_if_due().await
    }

    /// Switches to the newest configuration received, if it is newer than the one running,
    /// and acknowledges it to the control service (`seq`: the first iteration under it).
    pub async fn switch_if_due(&mut self) -> Result<(), crate::NodeError> {
        let version = self.wanted_version;
        if version <= self.core.config_version() {
            return Ok(());
        }
        let id = self.links.id;
        match self.core.switch_to(version) {
            Ok(()) => {
                let seq = self.core.iteration() + 1;
                if let Some(at) = self
                    .received_configs
                    .iter()
                    .position(|(v, _, _)| *v == version)
                    && let Some((_, bytes, hz)) = self.received_configs.remove(at)
                {
                    self.received_configs.retain(|(v, _, _)| *v > version);
                    self.links.set_running_config(bytes);
                    self.reporting.set_rate(
                        hz.unwrap_or(self.file_telemetry_hz),
                        std::time::Instant::now(),
                    );
                }
                info!(
                    "node {id}: runs configuration {version} from iteration {seq} ({})",
                    self.core.kind()
                );
                self.links.publish_ack(version, seq).await
            }
            Err(e) => {
                tracing::warn!("node {id}: cannot switch to configuration {version}: {e}");
                self.wanted_version = self.core.config_version();
                Ok(())
            }
        }
    }

    /// Delivers again the updates held for neighbours whose replicas are not behind (those
    /// held for an unknown configuration version).
    fn retry_held(&mut self) {
        for slot in 0..self.pending.len() {
            if self.pending[slot].is_empty() || self.core.is_behind(self.links.neighbours[slot]) {
                continue;
            }
            for (_, u) in std::mem::take(&mut self.pending[slot]) {
                self.deliver(slot, u);
            }
        }
    }

    /// Records the snapshot after our update `seq` and publishes the update, unless it is
    /// held (`batched-single-bit` between batches: nothing goes on the wire). Every
    /// `keyframe_every`-th update published of a stateful scheme carries a keyframe (counted in
    /// updates, not iterations: a batched node's keyframes cost the same per message).
    pub async fn send(&mut self, seq: u64, payload: Payload) -> Result<(), crate::NodeError> {
        let (s, replica) = self.core.snapshot();
        debug_assert_eq!(s, seq);
        let config_version = self.core.config_version();
        if payload.is_held() {
            self.links.record(seq, config_version, replica);
            return Ok(());
        }
        // the core counted this update among those sent
        let published = self.core.counters().updates_sent;
        let every = self.keyframe_every;
        let keyframe = (every > 0 && self.core.stateful() && published.is_multiple_of(every))
            .then(|| replica.clone());
        self.links.record(seq, config_version, replica);
        // no-cooperation sends an empty payload: a heartbeat that keeps lockstep rounds and
        // runtime scheme switches uniform
        let update = WireUpdate {
            sender: self.links.id as u32,
            seq,
            config_version,
            payload,
            keyframe,
        };
        let bytes = update.encode_to_vec();
        self.encoded_bytes_sent += bytes.len() as u64;
        self.links.publish_update(bytes).await
    }

    /// After an iteration: its MSD goes into the trace of the next report, and the report goes
    /// if it is due (or `last`: the node's last iteration).
    pub async fn report_iteration(&mut self, last: bool) -> Result<(), crate::NodeError> {
        self.reporting
            .record(self.core.iteration(), self.core.msd());
        if last || self.reporting.due(std::time::Instant::now()) {
            self.report_now().await?;
        }
        Ok(())
    }

    /// Publishes a telemetry report now (with the trace since the previous one).
    pub async fn report_now(&mut self) -> Result<(), crate::NodeError> {
        let mut t = self.telemetry();
        self.reporting.take_into(&mut t, std::time::Instant::now());
        self.links.publish_telemetry(&t).await
    }

    /// What the node tells of itself (without the trace: [`Self::report_now`] adds it).
    pub fn telemetry(&self) -> pb::Telemetry {
        let c = self.core.counters();
        let sent = self.links.sent();
        pb::Telemetry {
            sender: self.links.id as u32,
            seq: self.core.iteration(),
            config_version: self.core.config_version(),
            estimate: self.core.estimate().to_vec(),
            msd: self.core.msd(),
            squared_error: self.core.squared_error(),
            payload_bits_sent: c.payload_bits_sent,
            encoded_bytes_sent: self.encoded_bytes_sent,
            updates_received: c.updates_received,
            updates_dropped: c.updates_dropped
                + self.links.updates_overflow.load(Ordering::Relaxed),
            updates_rejected: c.updates_rejected + self.malformed + self.forged,
            resyncs: c.resyncs,
            updates_sent: c.updates_sent,
            first_seq: 0,
            msd_trace: Vec::new(),
            telemetry_bytes_sent: sent.telemetry,
            ack_bytes_sent: sent.acks,
            reply_bytes_sent: sent.replies,
            excluded: self.core.excluded().map(|k| k as u32 + 1).collect(),
            exclusions: c.exclusions,
        }
    }

    pub fn report(&self) -> crate::NodeReport {
        crate::NodeReport {
            index: self.core.index(),
            iterations: self.core.iteration(),
            estimate: self.core.estimate().to_vec(),
            msd: self.core.msd(),
            counters: self.core.counters(),
            excluded: self.core.excluded().collect(),
            compromised: self.core.is_compromised(),
            malformed: self.malformed,
            forged: self.forged,
            bad_samples: self.bad_samples + self.links.samples_overflow.load(Ordering::Relaxed),
            encoded_bytes_sent: self.encoded_bytes_sent,
            sent: self.links.sent(),
            telemetry_reports: self.links.reports_sent(),
            bad_configs: self.bad_configs + self.links.configs_overflow.load(Ordering::Relaxed),
            config_version: self.core.config_version(),
            rounds_timed_out: self.rounds_timed_out,
            joined_at: self.core.started_at(),
        }
    }
}
