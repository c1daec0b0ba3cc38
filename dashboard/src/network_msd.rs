//! `network/msd_db`: the network MSD at iteration `t`, from reports that arrive out of step.
//!
//! Free-running nodes are never exactly in step and the dashboard may not see every report
//! (see [`crate::Policy`]), so the network value needs a precise definition:
//!
//! - **Value.** The network MSD at iteration `t` is `10 log10` of the mean, over the live nodes
//!   that have a report at or before `t` carrying an MSD, of the MSD of each node's *latest
//!   report at or before `t`*. A node whose report `t` is missing (decimated, or it publishes
//!   less often) counts with the one before.
//! - **When.** Iteration `t` is settled, and logged once, when every *participating* node has
//!   reported an iteration `≥ t`. Participating: live, and neither behind what is already
//!   logged (a restarted node, whose `seq` starts again at 1, or one that joined late) nor more
//!   than [`Policy::max_lag`](crate::Policy::max_lag) iterations behind the most advanced live
//!   node. Non-participating live nodes still count, with their latest report: they cannot
//!   hold the network back.
//! - **Which iterations.** The iterations logged are those at which at least one participating
//!   node reported, in increasing order, each exactly once: the series never repeats or goes
//!   back, and no value is invented for an iteration nobody reported.
//! - **Start.** Nothing is settled until every scenario node has reported once, or the
//!   logger [`arm`](NetworkMsd::arm)s it after [`Policy::join_grace`](crate::Policy::join_grace)
//!   with the nodes that did, so a node that is a few iterations late at start-up is not
//!   mistaken for a laggard.
//!
//! Live: a node is live from its first report until it leaves (its liveliness token went away
//! or it fell silent, see [`Policy::stale_after`](crate::Policy::stale_after)); a report brings
//! it back. Memory is bounded: the reports kept per node are those after the last settled
//! iteration, at most about `max_lag` of them.

use std::collections::VecDeque;

/// The settling state of `network/msd_db` (pure: no rerun, no clock).
#[derive(Debug, Clone)]
pub struct NetworkMsd {
    nodes: Vec<Track>,
    /// Every iteration `≤ through` is settled.
    through: u64,
    armed: bool,
    max_lag: u64,
}

#[derive(Debug, Clone, Default)]
struct Track {
    live: bool,
    /// `seq` of the newest report.
    latest: Option<u64>,
    /// MSD of the newest report at or before `through` (`Some(None)`: a report without MSD).
    base: Option<Option<f64>>,
    /// Reports after `through`, in increasing `seq`.
    pending: VecDeque<(u64, Option<f64>)>,
}

impl NetworkMsd {
    /// A network of `nodes` nodes (ids `1..=nodes`).
    pub fn new(nodes: usize, max_lag: u64) -> Self {
        Self {
            nodes: vec![Track::default(); nodes],
            through: 0,
            armed: false,
            max_lag: max_lag.max(1),
        }
    }

    /// The last settled iteration (0: none yet).
    pub fn through(&self) -> u64 {
        self.through
    }

    /// Whether settling has started (every node reported, or [`Self::arm`]).
    pub fn is_armed(&self) -> bool {
        self.armed
    }

    /// Starts settling with the nodes that reported so far.
    pub fn arm(&mut self) {
        self.armed = true;
    }

    /// Node `k` (1-based) reported iteration `seq`; `seq` must exceed its previous report's
    /// (the logger calls [`Self::restart`] first when it went back). Ignored otherwise, and for
    /// unknown nodes.
    pub fn report(&mut self, k: usize, seq: u64, msd: Option<f64>) {
        let through = self.through;
        let Some(track) = k.checked_sub(1).and_then(|i| self.nodes.get_mut(i)) else {
            return;
        };
        if track.latest.is_some_and(|latest| seq <= latest) {
            return;
        }
        track.live = true;
        track.latest = Some(seq);
        if seq <= through {
            // behind what is settled: it counts with this report from now on
            track.pending.clear();
            track.base = Some(msd);
        } else {
            track.pending.push_back((seq, msd));
        }
    }

    /// Node `k` started again from iteration 1: its previous reports no longer count.
    pub fn restart(&mut self, k: usize) {
        if let Some(track) = k.checked_sub(1).and_then(|i| self.nodes.get_mut(i)) {
            *track = Track::default();
        }
    }

    /// Node `k` left: it no longer counts until it reports again.
    pub fn leave(&mut self, k: usize) {
        if let Some(track) = k.checked_sub(1).and_then(|i| self.nodes.get_mut(i)) {
            track.live = false;
            track.base = None;
            track.pending.clear();
        }
    }

    /// Whether node `k` is live.
    pub fn is_live(&self, k: usize) -> bool {
        k.checked_sub(1)
            .and_then(|i| self.nodes.get(i))
            .is_some_and(|t| t.live)
    }

    /// Settles every iteration that can be: `(t, network MSD, linear)` in increasing `t`.
    pub fn advance(&mut self) -> Vec<(u64, f64)> {
        if !self.armed {
            if self.nodes.iter().all(|t| t.latest.is_some()) {
                self.armed = true;
            } else {
                return Vec::new();
            }
        }
        let top = self
            .nodes
            .iter()
            .filter(|t| t.live)
            .filter_map(|t| t.latest)
            .max();
        let Some(top) = top else {
            return Vec::new();
        };
        let floor = self.through.max(top.saturating_sub(self.max_lag));
        let frontier = self
            .nodes
            .iter()
            .filter(|t| t.live)
            .filter_map(|t| t.latest)
            .filter(|&latest| latest >= floor)
            .min();
        let Some(frontier) = frontier.filter(|&f| f > self.through) else {
            return Vec::new();
        };
        let mut iterations: Vec<u64> = self
            .nodes
            .iter()
            .filter(|t| t.live)
            .flat_map(|t| t.pending.iter().map(|&(seq, _)| seq))
            .filter(|&seq| seq <= frontier)
            .collect();
        iterations.sort_unstable();
        iterations.dedup();
        let mut out = Vec::with_capacity(iterations.len());
        for &t in &iterations {
            let (mut sum, mut count) = (0.0, 0usize);
            for track in self.nodes.iter_mut().filter(|t| t.live) {
                while let Some(&(seq, msd)) = track.pending.front() {
                    if seq > t {
                        break;
                    }
                    track.base = Some(msd);
                    track.pending.pop_front();
                }
                if let Some(Some(msd)) = track.base {
                    sum += msd;
                    count += 1;
                }
            }
            if count > 0 {
                out.push((t, sum / count as f64));
            }
        }
        self.through = frontier;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn iterations(points: &[(u64, f64)]) -> Vec<u64> {
        points.iter().map(|p| p.0).collect()
    }

    #[test]
    fn settles_when_every_node_passed_t() {
        let mut n = NetworkMsd::new(2, 1000);
        n.report(1, 1, Some(1.0));
        n.report(1, 2, Some(1.0));
        assert!(n.advance().is_empty(), "node 2 has not reported yet");
        n.report(2, 1, Some(3.0));
        assert_eq!(n.advance(), vec![(1, 2.0)]);
        n.report(2, 2, Some(5.0));
        n.report(2, 3, Some(5.0));
        assert_eq!(n.advance(), vec![(2, 3.0)]);
        assert_eq!(n.through(), 2);
    }

    #[test]
    fn a_missing_report_counts_with_the_one_before() {
        let mut n = NetworkMsd::new(2, 1000);
        for t in 1..=10 {
            n.report(1, t, Some(t as f64));
            if t % 2 == 1 {
                n.report(2, t, Some(0.0));
            }
        }
        n.report(2, 11, Some(0.0));
        let points = n.advance();
        assert_eq!(iterations(&points), (1..=10).collect::<Vec<_>>());
        // at t = 4 node 2's latest report is t = 3 (MSD 0)
        assert_eq!(points[3], (4, 2.0));
    }

    #[test]
    fn each_iteration_is_settled_once_and_in_order() {
        let mut n = NetworkMsd::new(3, 1000);
        let mut all = Vec::new();
        for t in 1..=50u64 {
            for k in [3, 1, 2] {
                n.report(k, t, Some(0.5));
                all.extend(n.advance());
            }
        }
        assert_eq!(iterations(&all), (1..=50).collect::<Vec<_>>());
    }

    #[test]
    fn a_restarted_node_counts_without_holding_the_network_back() {
        let mut n = NetworkMsd::new(2, 1000);
        for t in 1..=100 {
            n.report(1, t, Some(1.0));
            n.report(2, t, Some(1.0));
        }
        assert_eq!(n.advance().len(), 100);
        n.restart(2);
        n.report(2, 1, Some(9.0));
        n.report(1, 101, Some(1.0));
        assert_eq!(n.advance(), vec![(101, 5.0)]);
    }

    #[test]
    fn a_node_that_left_neither_counts_nor_blocks() {
        let mut n = NetworkMsd::new(2, 1000);
        n.report(1, 1, Some(1.0));
        n.report(2, 1, Some(3.0));
        assert_eq!(n.advance(), vec![(1, 2.0)]);
        n.leave(2);
        n.report(1, 2, Some(1.0));
        assert_eq!(n.advance(), vec![(2, 1.0)]);
        assert!(!n.is_live(2));
    }

    #[test]
    fn a_far_laggard_stops_holding_the_network_back() {
        let mut n = NetworkMsd::new(2, 10);
        n.report(2, 1, Some(3.0));
        for t in 1..=30 {
            n.report(1, t, Some(1.0));
        }
        let points = n.advance();
        assert_eq!(points.first(), Some(&(1, 2.0)));
        assert_eq!(points.last().map(|p| p.0), Some(30));
    }

    #[test]
    fn waits_for_every_node_unless_armed() {
        let mut n = NetworkMsd::new(3, 1000);
        n.report(1, 1, Some(1.0));
        n.report(2, 1, Some(1.0));
        assert!(n.advance().is_empty());
        n.arm();
        assert_eq!(n.advance(), vec![(1, 1.0)]);
    }

    #[test]
    fn reports_without_msd_are_left_out_of_the_mean() {
        let mut n = NetworkMsd::new(2, 1000);
        n.report(1, 1, None);
        n.report(2, 1, Some(4.0));
        assert_eq!(n.advance(), vec![(1, 4.0)]);
        let mut m = NetworkMsd::new(1, 1000);
        m.report(1, 1, None);
        assert!(m.advance().is_empty(), "no MSD, no value");
        assert_eq!(m.through(), 1, "but the iteration is settled");
    }
}
