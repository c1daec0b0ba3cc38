//! The network-wide series: `network/msd_db` as [`NetworkMsd`](crate::NetworkMsd) settles it,
//! and `network/topology` (node colours by MSD, graph positions).

use diffusion_estimator::Scenario;
use rerun::{GraphNodes, Scalars};

use super::Logger;
use crate::colormap;
use crate::entities::{self, db};

impl Logger {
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
    ///
    /// [`Policy::join_grace`]: crate::Policy::join_grace
    pub fn arm_network(&mut self, wall: f64) {
        if !self.network.is_armed() {
            self.network.arm();
            let points = self.network.advance();
            self.log_network(points, wall);
        }
    }

    pub(super) fn log_network(&mut self, points: Vec<(u64, f64)>, wall: f64) {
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

    pub(super) fn log_topology_now(&mut self, wall: f64) {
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
                // 100 labels cover the graph: beyond a few dozen, they show on hover
                .with_show_labels(self.nodes.len() <= 30),
        );
        self.check(r);
        self.log_spread(wall);
        self.topology_logged = (self.network.through(), wall);
        self.topology_dirty = false;
    }

    /// Re-logs the topology colours if they changed and [`Policy::topology_period`] passed
    /// since the last time (for networks too slow to reach [`Policy::topology_every`]
    /// iterations in that time).
    ///
    /// [`Policy::topology_period`]: crate::Policy::topology_period
    /// [`Policy::topology_every`]: crate::Policy::topology_every
    pub fn refresh_topology(&mut self, wall: f64) {
        let (_, at_wall) = self.topology_logged;
        if self.topology_dirty && wall - at_wall >= self.policy.topology_period.as_secs_f64() {
            self.set_time(self.network.through(), Some(wall));
            self.log_topology_now(wall);
        }
    }

    /// Ids (1-based) of the nodes that reported and did not leave.
    pub fn live_nodes(&self) -> Vec<usize> {
        (1..=self.nodes.len())
            .filter(|&k| self.network.is_live(k))
            .collect()
    }
}

/// Graph positions: the topology's own (unit square) when it has a geometry, else a circle,
/// node 1 at the top and clockwise. In the graph view's units.
pub(super) fn layout(scenario: &Scenario) -> Vec<[f32; 2]> {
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
