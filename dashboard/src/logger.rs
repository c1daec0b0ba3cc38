//! The pure part of the dashboard: decoded telemetry, configuration and liveliness events in,
//! rerun log calls out.
//!
//! [`Logger`] knows nothing of zenoh, threads or clocks: the caller hands it each message with
//! the wall-clock time to log it at, so the tests drive it with synthetic messages into an
//! in-memory recording and inspect exactly what was logged. The [`Dashboard`](crate::Dashboard)
//! drives it from its logging thread.
//!
//! What it logs (entity paths in [`crate::entities`]):
//! - per report that is not thinned ([`Policy::node_every`]): `nodes/<k>/msd_db` at every
//!   iteration its MSD trace covers (a node reports a few times per second, with the MSD of
//!   each iteration since its previous report; thinned to every `node_every`-th) and
//!   `nodes/<k>/estimate` (m scalars) at `iteration = seq`;
//! - `nodes/<k>/payload_bits`, `…/updates_dropped`, `…/updates_rejected`, `…/resyncs`: step
//!   series (`StepAfter`), logged on the node's first report, whenever the value changes, and
//!   at least every [`Policy::topology_every`] of its iterations so the line reaches the
//!   present. Payload bits per node-iteration is `Δpayload_bits_sent / Δseq` since the
//!   previous logged report, so `full` (m = 6: 384 bits) switching to `single-bit-sign` shows
//!   as 384 → 1 at the switch;
//! - `network/msd_db` at every iteration [`NetworkMsd`] settles;
//! - `network/topology`: the graph once (edges static), node colours again when the network
//!   advanced [`Policy::topology_every`] iterations and [`Policy::topology_period`] passed;
//! - `events/config`: one entry per configuration version (a republished version is ignored),
//!   at the network iteration reached; `events/nodes`: first reports, departures, restarts, version
//!   switches;
//! - `diagnostics/decimated` and `diagnostics/malformed` when [`Logger::log_diagnostics`] is
//!   called and they changed.
//!
//! Input is never trusted: a report with a sender outside `1..=N`, iteration 0, an estimate
//! that is not `m` finite values, or a non-finite or negative MSD is refused and counted, never
//! a panic. A failed rerun log call is counted and warned about once.

use std::collections::BTreeSet;

use diffusion_estimator::Scenario;
use diffusion_proto::WireConfig;
use diffusion_proto::pb;
use rerun::{
    EntityPath, GraphEdges, GraphNodes, RecordingStream, Scalars, SeriesLines, TextLog,
    TextLogLevel, components::InterpolationMode,
};

use crate::colormap;
use crate::entities::{self, NodePaths, db};
use crate::network_msd::NetworkMsd;
use crate::policy::Policy;

/// What became of one telemetry report.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Its per-node series were logged.
    Logged,
    /// Counted for `network/msd_db`, but its per-node series were thinned out
    /// ([`Policy::node_every`]): decimated.
    Thinned,
    /// The same iteration of that node again (a free-running node re-reports its last
    /// iteration when it stops): not logged again, counted as repeated.
    Repeated,
    /// Refused (see [`Refusal`]).
    Refused(Refusal),
}

/// Why a report was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// The sender is not a node of the scenario (`1..=N`).
    Sender,
    /// Iteration 0 (iterations are 1-based).
    SeqZero,
    /// The estimate does not have the scenario's `m` values.
    Dimension,
    /// A NaN or infinite estimate value, or an MSD that is not a finite non-negative number.
    NotFinite,
    /// An MSD trace that does not check ([`diffusion_proto::telemetry::msd_series`]): too
    /// long, not ending at the report's iteration, or beyond the dB range.
    Trace,
}

/// What the logger did so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LoggerStats {
    /// Reports handed to [`Logger::telemetry`].
    pub reports: u64,
    /// Reports whose per-node series were logged.
    pub logged: u64,
    /// Reports thinned out ([`Outcome::Thinned`]).
    pub thinned: u64,
    /// Repeated iterations ([`Outcome::Repeated`]).
    pub repeated: u64,
    /// Reports refused ([`Outcome::Refused`]).
    pub refused: u64,
    /// Values logged to `network/msd_db`.
    pub network_points: u64,
    /// The last iteration logged to `network/msd_db`.
    pub last_iteration: Option<u64>,
    /// Configuration versions logged to `events/config`.
    pub config_versions: u64,
    /// Configuration messages of a version already logged (republications).
    pub config_repeats: u64,
    /// Rerun log calls that failed.
    pub log_errors: u64,
}

#[derive(Debug)]
struct NodeState {
    paths: NodePaths,
    last_seq: Option<u64>,
    /// `(seq, payload_bits_sent)` of the last report whose per-node series were logged.
    last_logged: Option<(u64, u64)>,
    /// The step series (payload bits, dropped, rejected, resyncs) as last logged, and when.
    steps: Option<(u64, [f64; 4])>,
    msd_db: Option<f64>,
    config_version: Option<u64>,
    left: bool,
    /// The neighbours its last report said it leaves out (node ids), as last logged.
    excluded: Vec<u32>,
}

/// Turns decoded messages into rerun log calls (see the module docs).
pub struct Logger {
    rec: RecordingStream,
    policy: Policy,
    dimension: usize,
    nodes: Vec<NodeState>,
    network: NetworkMsd,
    network_path: EntityPath,
    versions: BTreeSet<u64>,
    node_ids: Vec<String>,
    positions: Vec<[f32; 2]>,
    /// `(iteration, wall secs)` of the last topology colours; whether they changed since.
    topology_logged: (u64, f64),
    topology_dirty: bool,
    /// Decimated and malformed before the logger (the inbox), set by the caller.
    upstream: (u64, u64),
    diagnostics_logged: Option<(u64, u64)>,
    stats: LoggerStats,
    warned_log_error: bool,
}

/// Largest number of configuration versions remembered (the oldest are forgotten).
const MAX_VERSIONS: usize = 4096;

impl Logger {
    /// A logger of `scenario`'s network into `rec`; logs the static parts at once (series
    /// names and styles, the graph's edges and its nodes in grey at iteration 0).
    pub fn new(rec: RecordingStream, scenario: &Scenario, policy: &Policy) -> Self {
        let policy = policy.sanitized();
        let n = scenario.nodes();
        // Rerun's automatic `log_time` would duplicate `wall_time`.
        rec.set_log_time_enabled(false);
        let node_ids: Vec<String> = (1..=n).map(|k| k.to_string()).collect();
        let positions = layout(scenario);
        let mut logger = Self {
            rec,
            dimension: scenario.dimension(),
            nodes: (1..=n)
                .map(|k| NodeState {
                    paths: NodePaths::new(k),
                    last_seq: None,
                    last_logged: None,
                    steps: None,
                    msd_db: None,
                    config_version: None,
                    left: false,
                    excluded: Vec::new(),
                })
                .collect(),
            network: NetworkMsd::new(n, policy.max_lag),
            network_path: EntityPath::from(entities::NETWORK_MSD_DB),
            versions: BTreeSet::new(),
            node_ids,
            positions,
            topology_logged: (0, f64::NEG_INFINITY),
            topology_dirty: false,
            upstream: (0, 0),
            diagnostics_logged: None,
            stats: LoggerStats::default(),
            warned_log_error: false,
            policy,
        };
        logger.log_statics(scenario);
        logger
    }

    fn log_statics(&mut self, scenario: &Scenario) {
        let step = || SeriesLines::new().with_interpolation_mode(InterpolationMode::StepAfter);
        let mut result = self.rec.log_static(
            entities::NETWORK_MSD_DB,
            &SeriesLines::new().with_names(["network MSD (dB)"]),
        );
        for (i, node) in self.nodes.iter().enumerate() {
            let k = i + 1;
            let p = &node.paths;
            let names: Vec<String> = (1..=self.dimension)
                .map(|j| format!("node {k} w[{j}]"))
                .collect();
            for r in [
                self.rec.log_static(
                    p.msd_db.clone(),
                    &SeriesLines::new().with_names([format!("node {k}")]),
                ),
                self.rec
                    .log_static(p.estimate.clone(), &SeriesLines::new().with_names(names)),
                self.rec.log_static(
                    p.payload_bits.clone(),
                    &step().with_names([format!("node {k} bits/iteration")]),
                ),
                self.rec.log_static(
                    p.updates_dropped.clone(),
                    &step().with_names([format!("node {k} updates dropped")]),
                ),
                self.rec.log_static(
                    p.updates_rejected.clone(),
                    &step().with_names([format!("node {k} updates rejected")]),
                ),
                self.rec.log_static(
                    p.resyncs.clone(),
                    &step().with_names([format!("node {k} resyncs")]),
                ),
            ] {
                result = result.and(r);
            }
        }
        for (path, name) in [
            (entities::DIAGNOSTICS_DECIMATED, "reports decimated"),
            (entities::DIAGNOSTICS_MALFORMED, "messages malformed"),
        ] {
            let r = self
                .rec
                .log_static(path, &step().with_names([name.to_string()]));
            result = result.and(r);
        }
        let edges: Vec<(String, String)> = scenario
            .topology
            .edges()
            .into_iter()
            .map(|(a, b)| ((a + 1).to_string(), (b + 1).to_string()))
            .collect();
        let r = self.rec.log_static(
            entities::NETWORK_TOPOLOGY,
            &GraphEdges::new(edges).with_undirected_edges(),
        );
        self.check(result.and(r));
        self.set_time(0, None);
        self.log_topology_now(f64::NEG_INFINITY);
    }

    /// Number of nodes of the scenario.
    pub fn nodes(&self) -> usize {
        self.nodes.len()
    }

    /// The recording this logger writes to.
    pub fn recording(&self) -> &RecordingStream {
        &self.rec
    }

    /// What the logger did so far.
    pub fn stats(&self) -> LoggerStats {
        self.stats
    }

    /// The last settled network iteration (0: none yet).
    pub fn network_iteration(&self) -> u64 {
        self.network.through()
    }

    /// Whether `network/msd_db` has started settling.
    pub fn network_armed(&self) -> bool {
        self.network.is_armed()
    }

    /// Starts `network/msd_db` with the nodes that reported so far (after
    /// [`Policy::join_grace`]).
    pub fn arm_network(&mut self, wall: f64) {
        if !self.network.is_armed() {
            self.network.arm();
            let points = self.network.advance();
            self.log_network(points, wall);
        }
    }

    fn check(&mut self, result: rerun::RecordingStreamResult<()>) {
        if let Err(e) = result {
            self.stats.log_errors += 1;
            if !self.warned_log_error {
                self.warned_log_error = true;
                tracing::warn!("dashboard: a rerun log call failed (counted, warned once): {e}");
            }
        }
    }

    fn set_time(&self, iteration: u64, wall: Option<f64>) {
        self.rec.set_time_sequence(
            entities::ITERATION,
            i64::try_from(iteration).unwrap_or(i64::MAX),
        );
        match wall {
            Some(w) if w.is_finite() => self
                .rec
                .set_timestamp_secs_since_epoch(entities::WALL_TIME, w),
            _ => self.rec.disable_timeline(entities::WALL_TIME),
        }
    }

    /// Logs one telemetry report, received at `wall` (seconds since the Unix epoch).
    pub fn telemetry(&mut self, t: &pb::Telemetry, wall: f64) -> Outcome {
        self.stats.reports += 1;
        let outcome = self.telemetry_inner(t, wall);
        match outcome {
            Outcome::Logged => self.stats.logged += 1,
            Outcome::Thinned => self.stats.thinned += 1,
            Outcome::Repeated => self.stats.repeated += 1,
            Outcome::Refused(_) => self.stats.refused += 1,
        }
        outcome
    }

    fn telemetry_inner(&mut self, t: &pb::Telemetry, wall: f64) -> Outcome {
        let k = t.sender as usize;
        if k == 0 || k > self.nodes.len() {
            return Outcome::Refused(Refusal::Sender);
        }
        if t.seq == 0 {
            return Outcome::Refused(Refusal::SeqZero);
        }
        if t.estimate.len() != self.dimension {
            return Outcome::Refused(Refusal::Dimension);
        }
        if t.estimate.iter().any(|x| !x.is_finite())
            || t.msd.is_some_and(|m| !(m.is_finite() && m >= 0.0))
        {
            return Outcome::Refused(Refusal::NotFinite);
        }
        // the MSD of every iteration since the node's previous report
        let Ok(series) = diffusion_proto::telemetry::msd_series(t) else {
            return Outcome::Refused(Refusal::Trace);
        };
        let seq = t.seq;
        let node = &self.nodes[k - 1];
        let mut events = Vec::new();
        match node.last_seq {
            Some(prev) if seq == prev => return Outcome::Repeated,
            Some(prev) if seq < prev => {
                events.push(format!("node {k} restarted: iteration {seq} after {prev}"));
            }
            None => events.push(format!("node {k}: first report, iteration {seq}")),
            Some(_) if node.left => events.push(format!("node {k} is back at iteration {seq}")),
            Some(_) => {}
        }
        let restarted = node.last_seq.is_some_and(|prev| seq < prev);
        if node.config_version.is_some_and(|v| v != t.config_version) {
            events.push(format!(
                "node {k} runs configuration version {} from iteration {seq}",
                t.config_version
            ));
        }
        if restarted {
            self.network.restart(k);
        }
        if series.is_empty() {
            self.network.report(k, seq, None);
        }
        for &(s, msd) in &series {
            self.network.report(k, s, Some(msd));
        }
        let node = &mut self.nodes[k - 1];
        if restarted {
            node.last_logged = None;
            node.steps = None;
        }
        node.last_seq = Some(seq);
        node.left = false;
        node.config_version = Some(t.config_version);
        if let Some(msd) = t.msd {
            node.msd_db = Some(db(msd));
            self.topology_dirty = true;
        }
        let due = node
            .last_logged
            .is_none_or(|(s, _)| seq >= s.saturating_add(self.policy.node_every));
        self.set_time(seq, Some(wall));
        for e in events {
            let r = self.rec.log(
                entities::EVENTS_NODES,
                &TextLog::new(e).with_level(TextLogLevel::INFO),
            );
            self.check(r);
        }
        // which neighbours it leaves out, on every report that changes it (ids of the
        // network only, at most N: a report is hostile until checked)
        let n = self.nodes.len();
        let excluded: Vec<u32> = t
            .excluded
            .iter()
            .copied()
            .filter(|&j| (1..=n).contains(&(j as usize)) && j as usize != k)
            .take(n)
            .collect();
        if excluded != self.nodes[k - 1].excluded {
            let text = if excluded.is_empty() {
                "leaves out no neighbour".to_string()
            } else {
                let ids: Vec<String> = excluded.iter().map(|j| format!("node {j}")).collect();
                format!("leaves out {}", ids.join(", "))
            };
            let path = self.nodes[k - 1].paths.excluded.clone();
            let r = self
                .rec
                .log(path, &TextLog::new(text).with_level(TextLogLevel::WARN));
            self.check(r);
            self.nodes[k - 1].excluded = excluded;
        }
        let outcome = if due {
            self.log_node(k, t, &series, wall);
            Outcome::Logged
        } else {
            Outcome::Thinned
        };
        let points = self.network.advance();
        self.log_network(points, wall);
        outcome
    }

    fn log_node(&mut self, k: usize, t: &pb::Telemetry, series: &[(u64, f64)], wall: f64) {
        let seq = t.seq;
        let node = &self.nodes[k - 1];
        let p = node.paths.clone();
        // the trace before this report's own iteration: one point per iteration (thinned
        // to every `node_every`-th, counted from the last logged point)
        let mut result = Ok(());
        let mut at = node.last_logged.map(|(s, _)| s);
        let every = self.policy.node_every;
        for &(s, msd) in series.iter().filter(|(s, _)| *s < seq) {
            if at.is_none_or(|a| s >= a.saturating_add(every)) {
                self.set_time(s, Some(wall));
                result = result.and(self.rec.log(p.msd_db.clone(), &Scalars::new([db(msd)])));
                at = Some(s);
            }
        }
        self.set_time(seq, Some(wall));
        let bits = match node.last_logged {
            Some((s0, b0)) if seq > s0 && t.payload_bits_sent >= b0 => {
                Some((t.payload_bits_sent - b0) as f64 / (seq - s0) as f64)
            }
            _ => None,
        };
        let previous = node.steps;
        if let Some(msd) = t.msd {
            result = result.and(self.rec.log(p.msd_db, &Scalars::new([db(msd)])));
        }
        let r = self
            .rec
            .log(p.estimate, &Scalars::new(t.estimate.iter().copied()));
        result = result.and(r);
        // the step series: bits (the previous value while there is no interval yet)
        let bits = bits.or(previous.map(|(_, v)| v[0]));
        let values = [
            bits.unwrap_or(f64::NAN),
            t.updates_dropped as f64,
            t.updates_rejected as f64,
            t.resyncs as f64,
        ];
        let heartbeat =
            previous.is_none_or(|(at, _)| seq >= at.saturating_add(self.policy.topology_every));
        let mut logged_any = false;
        for (i, path) in [
            p.payload_bits,
            p.updates_dropped,
            p.updates_rejected,
            p.resyncs,
        ]
        .into_iter()
        .enumerate()
        {
            let v = values[i];
            let changed = previous.is_none_or(|(_, old)| old[i] != v);
            if !v.is_nan() && (changed || heartbeat) {
                let r = self.rec.log(path, &Scalars::new([v]));
                result = result.and(r);
                logged_any = true;
            }
        }
        self.check(result);
        let node = &mut self.nodes[k - 1];
        node.last_logged = Some((seq, t.payload_bits_sent));
        if logged_any || previous.is_none() {
            node.steps = Some((seq, values));
        } else if let Some((at, _)) = previous {
            node.steps = Some((at, values));
        }
    }

    fn log_network(&mut self, points: Vec<(u64, f64)>, wall: f64) {
        if points.is_empty() {
            return;
        }
        for (t, msd) in points {
            self.set_time(t, Some(wall));
            let r = self
                .rec
                .log(self.network_path.clone(), &Scalars::new([db(msd)]));
            self.check(r);
            self.stats.network_points += 1;
            self.stats.last_iteration = Some(t);
        }
        let through = self.network.through();
        let (at, at_wall) = self.topology_logged;
        if through >= at.saturating_add(self.policy.topology_every)
            && wall - at_wall >= self.policy.topology_period.as_secs_f64()
        {
            self.set_time(through, Some(wall));
            self.log_topology_now(wall);
        }
    }

    fn log_topology_now(&mut self, wall: f64) {
        let range = self.policy.colour_range_db;
        let colours: Vec<rerun::Color> = self
            .nodes
            .iter()
            .map(|n| {
                let [r, g, b] = colormap::colour(n.msd_db, range);
                rerun::Color::from_rgb(r, g, b)
            })
            .collect();
        let labels: Vec<String> = self
            .nodes
            .iter()
            .zip(&self.node_ids)
            .map(|(n, id)| match n.msd_db {
                Some(v) => format!("{id}: {v:.1} dB"),
                None => id.clone(),
            })
            .collect();
        let r = self.rec.log(
            entities::NETWORK_TOPOLOGY,
            &GraphNodes::new(self.node_ids.iter().cloned())
                .with_positions(self.positions.iter().copied())
                .with_colors(colours)
                .with_labels(labels)
                .with_show_labels(true),
        );
        self.check(r);
        self.topology_logged = (self.network.through(), wall);
        self.topology_dirty = false;
    }

    /// Re-logs the topology colours if they changed and [`Policy::topology_period`] passed
    /// since the last time (for networks too slow to reach [`Policy::topology_every`]
    /// iterations in that time).
    pub fn refresh_topology(&mut self, wall: f64) {
        let (_, at_wall) = self.topology_logged;
        if self.topology_dirty && wall - at_wall >= self.policy.topology_period.as_secs_f64() {
            self.set_time(self.network.through(), Some(wall));
            self.log_topology_now(wall);
        }
    }

    /// Logs a configuration version to `events/config`, once per version (the control service
    /// republishes a version until every node acknowledged it). True when it was new.
    pub fn config(&mut self, c: &WireConfig, wall: f64) -> bool {
        if !self.versions.insert(c.version) {
            self.stats.config_repeats += 1;
            return false;
        }
        if self.versions.len() > MAX_VERSIONS {
            self.versions.pop_first();
        }
        self.stats.config_versions += 1;
        let mut text = format!(
            "version {}: scheme {}, mu {}, sigma {}, projection std {}",
            c.version,
            c.kind,
            summary(&c.mu),
            summary(&c.sigma),
            c.projection_std
        );
        let level = if c.nodes == self.nodes.len() {
            TextLogLevel::INFO
        } else {
            text.push_str(&format!(
                " (for {} nodes; this network has {})",
                c.nodes,
                self.nodes.len()
            ));
            TextLogLevel::WARN
        };
        self.set_time(self.network.through(), Some(wall));
        let r = self.rec.log(
            entities::EVENTS_CONFIG,
            &TextLog::new(text).with_level(level),
        );
        self.check(r);
        true
    }

    /// Node `k` left (`reason`: e.g. "its liveliness token went away"): it no longer counts
    /// for `network/msd_db` until it reports again.
    pub fn node_left(&mut self, k: usize, reason: &str, wall: f64) {
        let Some(node) = k.checked_sub(1).and_then(|i| self.nodes.get_mut(i)) else {
            return;
        };
        if node.left || node.last_seq.is_none() {
            return;
        }
        node.left = true;
        self.network.leave(k);
        self.set_time(self.network.through(), Some(wall));
        let r = self.rec.log(
            entities::EVENTS_NODES,
            &TextLog::new(format!("node {k} left: {reason}")).with_level(TextLogLevel::WARN),
        );
        self.check(r);
        // the others may settle now
        let points = self.network.advance();
        self.log_network(points, wall);
    }

    /// Ids (1-based) of the nodes that reported and did not leave.
    pub fn live_nodes(&self) -> Vec<usize> {
        (1..=self.nodes.len())
            .filter(|&k| self.network.is_live(k))
            .collect()
    }

    /// Tells the logger what was decimated and refused before it (the queue); the totals.
    pub fn set_upstream(&mut self, decimated: u64, malformed: u64) {
        self.upstream = (decimated, malformed);
    }

    /// Everything decimated: upstream (the queue) and thinned.
    pub fn decimated(&self) -> u64 {
        self.upstream.0 + self.stats.thinned
    }

    /// Everything malformed: upstream (undecodable) and refused here.
    pub fn malformed(&self) -> u64 {
        self.upstream.1 + self.stats.refused
    }

    /// Logs `diagnostics/decimated` and `diagnostics/malformed` if they changed.
    pub fn log_diagnostics(&mut self, wall: f64) {
        let now = (self.decimated(), self.malformed());
        if self.diagnostics_logged == Some(now) {
            return;
        }
        self.set_time(self.network.through(), Some(wall));
        let r = self.rec.log(
            entities::DIAGNOSTICS_DECIMATED,
            &Scalars::new([now.0 as f64]),
        );
        let r2 = self.rec.log(
            entities::DIAGNOSTICS_MALFORMED,
            &Scalars::new([now.1 as f64]),
        );
        self.check(r.and(r2));
        self.diagnostics_logged = Some(now);
    }

    /// The last words: settles what can be with the nodes that reported, logs the
    /// diagnostics and the topology colours, flushes the recording.
    pub fn finish(&mut self, wall: f64) -> LoggerStats {
        self.arm_network(wall);
        self.log_diagnostics(wall);
        if self.topology_dirty {
            self.set_time(self.network.through(), Some(wall));
            self.log_topology_now(wall);
        }
        if let Err(e) = self
            .rec
            .flush_with_timeout(std::time::Duration::from_secs(5))
        {
            tracing::warn!("dashboard: flushing the recording failed: {e}");
        }
        self.stats
    }
}

/// `0.05` when every node has the same value, else `0.01..0.05`.
fn summary(values: &[f64]) -> String {
    let min = values.iter().copied().fold(f64::INFINITY, f64::min);
    let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if values.is_empty() {
        "-".into()
    } else if min == max {
        format!("{min}")
    } else {
        format!("{min}..{max} (per node)")
    }
}

/// Graph positions: the topology's own (unit square) when it has a geometry, else a circle,
/// node 1 at the top and clockwise. In the graph view's units.
fn layout(scenario: &Scenario) -> Vec<[f32; 2]> {
    const SCALE: f64 = 300.0;
    let n = scenario.nodes();
    match scenario.topology.positions() {
        Some(p) if p.len() == n => p
            .iter()
            .map(|&[x, y]| [(x * SCALE) as f32, ((1.0 - y) * SCALE) as f32])
            .collect(),
        _ => (0..n)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / n.max(1) as f64;
                [
                    (SCALE / 2.0 * a.sin()) as f32,
                    (-SCALE / 2.0 * a.cos()) as f32,
                ]
            })
            .collect(),
    }
}
