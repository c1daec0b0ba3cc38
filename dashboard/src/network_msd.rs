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
//! it back. A node that left no longer holds the network back, but the reports it sent before
//! still count, up to the last iteration they reach: its liveliness token may go away before
//! its last report is read, and the reports of the others before, so clearing them would lose
//! iterations nobody else reported yet. Memory is bounded: the reports kept per node are those after the last settled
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
        // the reports of a node that left still count (they may be the only ones of their
        // iterations: the others' may have come before it left)
        let mut iterations: Vec<u64> = self
            .nodes
            .iter()
            .flat_map(|t| t.pending.iter().map(|&(seq, _)| seq))
            .filter(|&seq| seq <= frontier)
            .collect();
        iterations.sort_unstable();
        iterations.dedup();
        let mut out = Vec::with_capacity(iterations.len());
        for &t in &iterations {
            let (mut sum, mut count) = (0.0, 0usize);
            for track in &mut self.nodes {
                while let Some(&(seq, msd)) = track.pending.front() {
                    if seq > t {
                        break;
                    }
                    track.base = Some(msd);
                    track.pending.pop_front();
                }
                // a node that left counts up to the last iteration it reported
                let counts = track.live || track.latest.is_some_and(|latest| t <= latest);
                if let (true, Some(Some(msd))) = (counts, track.base) {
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

    /// xorshift64: the interleavings below, reproducible from the seed.
    struct Rng(u64);

    impl Rng {
        fn below(&mut self, n: usize) -> usize {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 % n as u64) as usize
        }
    }

    /// Every node reports every iteration `1..=50`, in chunks of 1-15 (a report's trace), and
    /// leaves at any moment (its liveliness token may be seen before its last report, or it
    /// fell silent and comes back): every iteration is logged, once and in order. Before the
    /// fix, a node that left took its unsettled reports with it and the network jumped over
    /// their iterations (CI saw 1995 of 2000 rows).
    #[test]
    fn no_iteration_is_lost_whatever_the_order_of_reports_and_departures() {
        const LAST: u64 = 50;
        for seed in 1..5000u64 {
            let mut rng = Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
            let nodes = 1 + rng.below(7);
            let mut chunks: Vec<VecDeque<(u64, u64)>> = vec![VecDeque::new(); nodes];
            for queue in &mut chunks {
                let mut from = 1;
                while from <= LAST {
                    let to = (from + rng.below(15) as u64).min(LAST);
                    queue.push_back((from, to));
                    from = to + 1;
                }
            }
            let mut left = vec![false; nodes];
            let mut n = NetworkMsd::new(nodes, 1000);
            let mut all = Vec::new();
            loop {
                let mut moves = Vec::new();
                for k in 0..nodes {
                    if !chunks[k].is_empty() {
                        moves.push((k, true));
                    }
                    if !left[k] {
                        moves.push((k, false));
                    }
                }
                if moves.is_empty() {
                    break;
                }
                let (k, report) = moves[rng.below(moves.len())];
                if report {
                    let (from, to) = chunks[k].pop_front().expect("a move only when it has one");
                    left[k] = false;
                    for t in from..=to {
                        n.report(k + 1, t, Some(1.0));
                    }
                } else {
                    left[k] = true;
                    n.leave(k + 1);
                }
                all.extend(n.advance());
            }
            n.arm();
            all.extend(n.advance());
            assert_eq!(
                iterations(&all),
                (1..=LAST).collect::<Vec<_>>(),
                "seed {seed}, {nodes} nodes"
            );
        }
    }

    #[test]
    fn a_node_that_left_counts_up_to_its_last_report() {
        let mut n = NetworkMsd::new(2, 1000);
        n.report(1, 1, Some(1.0));
        n.report(2, 1, Some(3.0));
        n.report(2, 2, Some(3.0));
        assert_eq!(n.advance(), vec![(1, 2.0)]);
        n.leave(2);
        n.report(1, 2, Some(1.0));
        n.report(1, 3, Some(1.0));
        assert_eq!(n.advance(), vec![(2, 2.0), (3, 1.0)]);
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
