//! The logger's lifecycle: construction (and the static parts logged at once), accessors,
//! the time and error bookkeeping every log call goes through, and the final flush.

use std::collections::BTreeSet;

use diffusion_estimator::Scenario;
use rerun::{EntityPath, GraphEdges, RecordingStream, SeriesLines, components::InterpolationMode};

use super::network::layout;
use super::{Logger, LoggerStats, NodeState};
use crate::entities::{self, NodePaths};
use crate::network_msd::NetworkMsd;
use crate::policy::Policy;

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
                    logged_wall: f64::NEG_INFINITY,
                    steps: None,
                    msd_db: None,
                    estimate: Vec::new(),
                    config_version: None,
                    left: false,
                    excluded: Vec::new(),
                })
                .collect(),
            network: NetworkMsd::new(n, policy.max_lag),
            network_path: EntityPath::from(entities::NETWORK_MSD_DB),
            versions: BTreeSet::new(),
            revoked: BTreeSet::new(),
            node_ids,
            positions,
            topology_logged: (0, f64::NEG_INFINITY),
            topology_dirty: false,
            spread_paths: entities::SPREAD
                .iter()
                .map(|(q, _, _, _)| EntityPath::from(entities::network_msd_spread(q)))
                .collect(),
            worst_logged: (Vec::new(), f64::NEG_INFINITY),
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
        for (q, _, name, [red, green, blue]) in entities::SPREAD {
            let r = self.rec.log_static(
                entities::network_msd_spread(q),
                &SeriesLines::new()
                    .with_names([format!("node MSD, {name}")])
                    .with_colors([rerun::Color::from_rgb(red, green, blue)]),
            );
            result = result.and(r);
        }
        let names: Vec<String> = (1..=self.dimension)
            .map(|j| format!("mean w[{j}]"))
            .collect();
        result = result.and(self.rec.log_static(
            entities::NETWORK_ESTIMATE_MEAN,
            &SeriesLines::new().with_names(names),
        ));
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

    pub(super) fn check(&mut self, result: rerun::RecordingStreamResult<()>) {
        if let Err(e) = result {
            self.stats.log_errors += 1;
            if !self.warned_log_error {
                self.warned_log_error = true;
                tracing::warn!("dashboard: a rerun log call failed (counted, warned once): {e}");
            }
        }
    }

    pub(super) fn set_time(&self, iteration: u64, wall: Option<f64>) {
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
