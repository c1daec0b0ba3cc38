//! A free-running node that restarts into a running network takes its first estimate from its
//! neighbours' latest snapshots instead of zero ([`NodeCore::warm_start`]).
//!
//! Why: from zero, a restarted node's reconstruction scores far worse than its neighbours'
//! own estimates while it re-converges, so the resilient combination (on by default in a
//! deployment) leaves it out for that whole time, as if it were lying (14.7 s in the compose
//! test before this). The snapshots come from the neighbours that saw it leave
//! (`state?rejoin=<me>`), so at a network's first start nobody answers and every node starts
//! from zero, as the simulator does. The start is the coordinate-wise median of the answers
//! (the mean of two), so that with three neighbours or more one lying snapshot cannot move
//! it; every value is checked like any received one. Its first update then carries a keyframe,
//! so its neighbours' replicas of it start warm too.
//!
//! [`NodeCore::warm_start`]: diffusion_estimator::node::NodeCore::warm_start

use diffusion_estimator::scheme::SchemeKind;
use diffusion_proto::Snapshot;

use super::Protocol;

/// The coordinate-wise median of `rows` (each `m` values; the mean of the two middle ones
/// for an even count).
fn median(rows: &[&[f64]], m: usize) -> Vec<f64> {
    (0..m)
        .map(|j| {
            let mut column: Vec<f64> = rows.iter().map(|r| r[j]).collect();
            column.sort_unstable_by(f64::total_cmp);
            let n = column.len();
            if n % 2 == 1 {
                column[n / 2]
            } else {
                0.5 * (column[n / 2 - 1] + column[n / 2])
            }
        })
        .collect()
}

impl Protocol {
    /// Starts the node from `snapshots` (its neighbours' latest, each naming a neighbour of
    /// this node) if it has not iterated yet and some fit: returns how many were used (0:
    /// it starts from zero). Not for `single-bit-projection`, whose replicas are directions,
    /// not estimates, nor for a node that does not cooperate.
    pub fn warm_start(&mut self, snapshots: &[Snapshot]) -> usize {
        let kind = self.core.kind();
        if matches!(
            kind,
            SchemeKind::SingleBitProjection | SchemeKind::NoCooperation
        ) {
            return 0;
        }
        let m = self.core.dimension();
        let rows: Vec<&[f64]> = snapshots
            .iter()
            .filter(|s| {
                (s.sender as usize)
                    .checked_sub(1)
                    .is_some_and(|k| self.slot(k).is_some() && !self.is_revoked(k))
            })
            .filter(|s| s.replica.len() >= m)
            .map(|s| &s.replica[..m])
            .collect();
        if rows.is_empty() {
            return 0;
        }
        if !self.core.warm_start(&median(&rows, m)) {
            return 0;
        }
        self.keyframe_next = self.core.stateful();
        rows.len()
    }
}

#[cfg(test)]
mod tests {
    use super::median;

    #[test]
    fn one_far_row_of_three_does_not_move_the_median() {
        let rows: [&[f64]; 3] = [&[1.0, 2.0], &[1.2, 2.2], &[-50.0, 90.0]];
        assert_eq!(median(&rows, 2), vec![1.0, 2.2]);
        let two: [&[f64]; 2] = [&[1.0, 2.0], &[3.0, 4.0]];
        assert_eq!(median(&two, 2), vec![2.0, 3.0]);
    }
}
