//! What both modes do around the protocol: turn events (bytes on a key, liveliness, a tick)
//! into [`Protocol`] calls, with a harness's fault injection ([`Hooks`]), and what comes back
//! into publications and log lines; the node's telemetry and report.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use diffusion_estimator::Scenario;
use diffusion_estimator::node::NodeCore;
use diffusion_estimator::scheme::Payload;
use diffusion_proto::pb;
use tokio::time::Instant;
use tracing::{info, warn};

use crate::hooks::{Hooks, Inspection, ReplicaState};
use crate::links::Links;
use crate::protocol::{Protocol, Round, Signals};
use crate::reporting::Reporting;
use crate::warnings::Warnings;

/// How long a starting node waits for the control service's current configuration.
const CONFIG_FETCH: Duration = Duration::from_secs(1);

/// The node's state beside its protocol: the links, the telemetry clock, the test hooks.
pub(crate) struct Shell {
    pub proto: Protocol,
    pub links: Links,
    /// A harness's fault injection and inspection (none in production).
    hooks: Option<Arc<dyn Hooks>>,
    /// Time zero of the protocol's clock.
    start: Instant,
    /// The telemetry rate of version 0 (the network file's).
    file_telemetry_hz: f64,
    /// When the next telemetry report goes, and the MSD trace since the last one.
    reporting: Reporting,
    /// Told the node's progress every iteration.
    pub progress: Option<Arc<crate::Progress>>,
    /// Its certificate's expiry in Unix seconds, for its telemetry (0: none).
    pub certificate_expires_unix: u64,
    /// Refused input is said once per neighbour and kind per interval.
    pub warnings: Warnings,
    /// Once cancelled (the node is stopping), neighbours leaving is not news: said at debug
    /// level, so a clean stop of a whole network is quiet.
    pub stopping: tokio_util::sync::CancellationToken,
    /// The iterations of a bounded run: a neighbour whose telemetry reported all of them and
    /// then leaves has finished, which is not news either (said at debug level).
    pub finish_at: Option<u64>,
}

impl Shell {
    pub fn new(
        core: NodeCore,
        links: Links,
        scenario: Arc<Scenario>,
        hooks: Option<Arc<dyn Hooks>>,
        keyframe_every: u64,
        telemetry_hz: f64,
    ) -> Self {
        Self {
            proto: Protocol::new(core, &links.neighbours, scenario, keyframe_every),
            links,
            hooks,
            start: Instant::now(),
            file_telemetry_hz: telemetry_hz,
            reporting: Reporting::new(telemetry_hz, std::time::Instant::now()),
            progress: None,
            certificate_expires_unix: 0,
            warnings: Warnings::default(),
            stopping: tokio_util::sync::CancellationToken::new(),
            finish_at: None,
        }
    }

    /// The protocol's clock.
    fn now(&self) -> Duration {
        self.start.elapsed()
    }

    /// Logs what the protocol noticed: refusals rate-limited per neighbour and kind, events
    /// once.
    fn say(&mut self) {
        let id = self.links.id;
        for notice in self.proto.take_notices() {
            match notice.warning() {
                Some((slot, kind)) => {
                    self.warnings
                        .warn(slot, kind, || format!("node {id}: {notice}"));
                }
                None if notice.is_warning() => warn!("node {id}: {notice}"),
                None if notice.is_departure()
                    && (self.stopping.is_cancelled() || self.finished(&notice)) =>
                {
                    tracing::debug!("node {id}: {notice}")
                }
                None => info!("node {id}: {notice}"),
            }
        }
    }

    /// Whether `notice` is about a neighbour that reported the last iteration of a bounded run.
    fn finished(&self, notice: &crate::protocol::Notice) -> bool {
        let (Some(n), crate::protocol::Notice::Live { k, .. }) = (self.finish_at, notice) else {
            return false;
        };
        self.proto
            .slot(*k)
            .and_then(|slot| self.links.reported.get(slot))
            .is_some_and(|r| r.load(std::sync::atomic::Ordering::Relaxed) >= n)
    }

    /// Whether fault injection cuts the link between nodes `a` and `b`.
    pub fn is_cut(&self, a: usize, b: usize) -> bool {
        self.hooks.as_ref().is_some_and(|h| h.is_cut(a, b))
    }

    /// What the links and fault injection tell of neighbour slot `slot`.
    fn signals(links: &Links, hooks: Option<&Arc<dyn Hooks>>, me: usize, slot: usize) -> Signals {
        let k = links.neighbours[slot];
        let presence = &links.presence[slot];
        let heard = &links.heard[slot];
        Signals {
            alive: links.alive(slot),
            arrivals: presence.arrivals.load(Ordering::Relaxed),
            reports: heard.reports.load(Ordering::Relaxed),
            version: heard.version.load(Ordering::Relaxed),
            cut: hooks.is_some_and(|h| h.is_cut(me, k)),
        }
    }

    /// While fault injection freezes this node: waits (`false` once `shutdown` fires).
    pub async fn wait_while_frozen(&self, shutdown: &tokio_util::sync::CancellationToken) -> bool {
        let me = self.proto.core.index();
        let Some(hooks) = &self.hooks else {
            return true;
        };
        while hooks.is_frozen(me) {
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
            let core = &self.proto.core;
            p.set(core.iteration(), core.config_version(), core.msd());
        }
    }

    /// Answers pending inspection requests (one atomic load when there are none).
    pub fn serve_inspection(&self) {
        let Some(hooks) = &self.hooks else {
            return;
        };
        let core = &self.proto.core;
        hooks.inspect(core.index(), &|| Inspection {
            index: core.index(),
            iteration: core.iteration(),
            own: core.snapshot(),
            replicas: self
                .links
                .neighbours
                .iter()
                .map(|&k| ReplicaState {
                    neighbour: k,
                    applied: core.applied(k).unwrap_or(0),
                    behind: core.is_behind(k),
                    live: core.is_live(k),
                    replica: core.replica_state(k).unwrap_or_default(),
                })
                .collect(),
        });
    }

    /// Unpaced free-running: whether iteration `t` must wait for a slower neighbour
    /// ([`Protocol::holds_back`]).
    pub fn holds_back(&self, t: u64) -> bool {
        let me = self.proto.core.index();
        self.proto.holds_back(t, |slot| {
            Self::signals(&self.links, self.hooks.as_ref(), me, slot)
        })
    }

    /// Follows the neighbours' liveliness and freshness ([`Protocol::refresh_presence`]).
    pub fn refresh_presence(&mut self, stale_after: Option<Duration>) {
        let now = self.now();
        let me = self.proto.core.index();
        let (links, hooks) = (&self.links, self.hooks.as_ref());
        self.proto.refresh_presence(now, stale_after, |slot| {
            Self::signals(links, hooks, me, slot)
        });
        self.say();
    }

    /// Decodes and checks bytes received on the update key of neighbour slot `slot`
    /// ([`Protocol::check_update`]); `None` when refused or lost to fault injection.
    pub fn accept(&mut self, slot: usize, bytes: &[u8]) -> Option<diffusion_proto::WireUpdate> {
        let update = self.proto.check_update(slot, bytes);
        self.say();
        let update = update?;
        let from = self.proto.neighbour(slot);
        let me = self.proto.core.index();
        if self
            .hooks
            .as_ref()
            .is_some_and(|h| h.drops(from, me, update.seq))
        {
            return None;
        }
        let now = self.now();
        self.proto.heard(slot, now);
        Some(update)
    }

    /// Applies (or holds) an update of neighbour slot `slot` ([`Protocol::deliver`]).
    pub fn deliver(&mut self, slot: usize, update: diffusion_proto::WireUpdate) {
        self.proto.deliver(slot, update);
        self.say();
    }

    /// Starts lockstep round `t` ([`Protocol::begin_round`]).
    pub fn begin_round(&mut self, t: u64) -> Round {
        let links = &self.links;
        let round = self.proto.begin_round(t, |slot| links.alive(slot));
        self.say();
        round
    }

    /// An update received during a lockstep round ([`Protocol::take`]).
    pub fn take(&mut self, round: &mut Round, slot: usize, update: diffusion_proto::WireUpdate) {
        self.proto.take(round, slot, update);
        self.say();
    }

    /// Applies a resync snapshot of neighbour `k` ([`Protocol::resynced`]).
    pub fn resynced(&mut self, k: usize, seq: u64, version: u64, replica: &[f64]) {
        self.proto.resynced(k, seq, version, replica);
        self.say();
    }

    /// Takes a `NetworkConfig` from the control service ([`Protocol::on_config`]).
    pub fn on_config(&mut self, bytes: &[u8]) {
        self.proto.on_config(bytes);
        self.say();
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

    /// Switches to the newest configuration received, if it is newer than the one running
    /// ([`Protocol::switch_if_due`]): serves it on `node/<k>/config`, takes its telemetry rate,
    /// and acknowledges it to the control service.
    pub async fn switch_if_due(&mut self) -> Result<(), crate::NodeError> {
        let switch = self.proto.switch_if_due();
        self.say();
        let Some(switch) = switch else {
            return Ok(());
        };
        if let Some((bytes, hz)) = switch.running {
            self.links.set_running_config(bytes);
            self.reporting.set_rate(
                hz.unwrap_or(self.file_telemetry_hz),
                std::time::Instant::now(),
            );
        }
        self.links.publish_ack(switch.version, switch.seq).await
    }

    /// Records the snapshot after our update `seq` and publishes the update unless it is held
    /// ([`Protocol::outgoing`]).
    pub async fn send(&mut self, seq: u64, payload: Payload) -> Result<(), crate::NodeError> {
        let out = self.proto.outgoing(seq, payload);
        self.links.record(out.seq, out.config_version, out.replica);
        match out.publish {
            Some(bytes) => self.links.publish_update(bytes).await,
            None => Ok(()),
        }
    }

    /// After an iteration: its MSD goes into the trace of the next report, and the report goes
    /// if it is due (or `last`: the node's last iteration).
    pub async fn report_iteration(&mut self, last: bool) -> Result<(), crate::NodeError> {
        self.reporting
            .record(self.proto.core.iteration(), self.proto.core.msd());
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
        let core = &self.proto.core;
        let counts = self.proto.counts;
        let c = core.counters();
        let sent = self.links.sent();
        pb::Telemetry {
            sender: self.links.id as u32,
            seq: core.iteration(),
            config_version: core.config_version(),
            estimate: core.estimate().to_vec(),
            msd: core.msd(),
            squared_error: core.squared_error(),
            payload_bits_sent: c.payload_bits_sent,
            encoded_bytes_sent: counts.encoded_bytes_sent,
            updates_received: c.updates_received,
            updates_dropped: c.updates_dropped
                + self.links.updates_overflow.load(Ordering::Relaxed),
            updates_rejected: c.updates_rejected
                + counts.malformed
                + counts.forged
                + counts.revoked,
            resyncs: c.resyncs,
            updates_sent: c.updates_sent,
            first_seq: 0,
            msd_trace: Vec::new(),
            telemetry_bytes_sent: sent.telemetry,
            ack_bytes_sent: sent.acks,
            reply_bytes_sent: sent.replies,
            excluded: core.excluded().map(|k| k as u32 + 1).collect(),
            exclusions: c.exclusions,
            certificate_expires_unix: self.certificate_expires_unix,
        }
    }

    pub fn report(&self) -> crate::NodeReport {
        let core = &self.proto.core;
        let counts = self.proto.counts;
        crate::NodeReport {
            index: core.index(),
            iterations: core.iteration(),
            estimate: core.estimate().to_vec(),
            msd: core.msd(),
            counters: core.counters(),
            excluded: core.excluded().collect(),
            compromised: core.is_compromised(),
            malformed: counts.malformed,
            forged: counts.forged,
            revoked: counts.revoked,
            bad_samples: counts.bad_samples + self.links.samples_overflow.load(Ordering::Relaxed),
            encoded_bytes_sent: counts.encoded_bytes_sent,
            sent: self.links.sent(),
            telemetry_reports: self.links.reports_sent(),
            bad_configs: counts.bad_configs + self.links.configs_overflow.load(Ordering::Relaxed),
            config_version: core.config_version(),
            rounds_timed_out: counts.rounds_timed_out,
            joined_at: core.started_at(),
        }
    }
}
