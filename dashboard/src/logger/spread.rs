//! The network at a glance, for networks too large for one line per node: the spread of the
//! nodes' MSD (`network/msd_spread/{p10,median,p90,worst}`), the worst few nodes by name
//! (`network/worst`), and the mean of the nodes' estimates (`network/estimate_mean`).
//!
//! Logged with the topology colours (at most every [`Policy::topology_period`]), from each
//! live node's latest report: the same numbers the graph is coloured by, so the bands and the
//! colours agree. The cost is a sort of N values per refresh, not per report.
//!
//! [`Policy::topology_period`]: crate::Policy::topology_period

use rerun::{Scalars, TextLog, TextLogLevel};

use super::Logger;
use crate::entities::{NETWORK_ESTIMATE_MEAN, NETWORK_WORST, SPREAD};

/// How many nodes `network/worst` names.
pub const WORST_FEW: usize = 3;
/// `network/worst` is logged when its set of nodes changes, at most this often (seconds).
const WORST_PERIOD_SECS: f64 = 5.0;

/// The value at quantile `q` of `sorted` (nearest rank; `q` = 1: the maximum).
fn quantile(sorted: &[f64], q: f64) -> Option<f64> {
    let last = sorted.len().checked_sub(1)?;
    let i = (q.clamp(0.0, 1.0) * last as f64).round() as usize;
    sorted.get(i.min(last)).copied()
}

impl Logger {
    /// Logs the spread, the worst few and the mean estimate at the current time (the caller
    /// set it).
    pub(super) fn log_spread(&mut self, wall: f64) {
        let live: Vec<(usize, f64)> = self
            .nodes
            .iter()
            .enumerate()
            .filter(|&(i, _)| self.network.is_live(i + 1))
            .filter_map(|(i, n)| n.msd_db.map(|v| (i + 1, v)))
            .collect();
        if live.is_empty() {
            return;
        }
        let mut sorted: Vec<f64> = live.iter().map(|&(_, v)| v).collect();
        sorted.sort_by(f64::total_cmp);
        let mut result = Ok(());
        for ((_, q, _, _), path) in SPREAD.iter().zip(&self.spread_paths) {
            if let Some(v) = quantile(&sorted, *q) {
                result = result.and(self.rec.log(path.clone(), &Scalars::new([v])));
            }
        }
        // the worst few, by name, when the set changes
        let mut worst = live;
        worst.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        worst.truncate(WORST_FEW);
        let mut ids: Vec<usize> = worst.iter().map(|&(k, _)| k).collect();
        ids.sort_unstable();
        let (last_ids, last_wall) = &self.worst_logged;
        if ids != *last_ids && (wall - last_wall >= WORST_PERIOD_SECS || !wall.is_finite()) {
            let named: Vec<String> = worst
                .iter()
                .map(|(k, v)| format!("node {k} {v:.1} dB"))
                .collect();
            let text = format!("worst: {}", named.join(", "));
            result = result.and(self.rec.log(
                NETWORK_WORST,
                &TextLog::new(text).with_level(TextLogLevel::INFO),
            ));
            self.worst_logged = (ids, wall);
        }
        // the mean of the live nodes' latest estimates
        let m = self.dimension;
        let mut sum = vec![0.0; m];
        let mut count = 0usize;
        for (i, n) in self.nodes.iter().enumerate() {
            if self.network.is_live(i + 1) && n.estimate.len() == m {
                for (s, x) in sum.iter_mut().zip(&n.estimate) {
                    *s += x;
                }
                count += 1;
            }
        }
        if count > 0 {
            let mean = sum.into_iter().map(|s| s / count as f64);
            result = result.and(self.rec.log(NETWORK_ESTIMATE_MEAN, &Scalars::new(mean)));
        }
        self.check(result);
    }
}

#[cfg(test)]
mod tests {
    use super::quantile;

    #[test]
    fn nearest_rank_quantiles() {
        let v: Vec<f64> = (1..=11).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.1), Some(2.0));
        assert_eq!(quantile(&v, 0.5), Some(6.0));
        assert_eq!(quantile(&v, 0.9), Some(10.0));
        assert_eq!(quantile(&v, 1.0), Some(11.0));
        assert_eq!(quantile(&[3.0], 0.1), Some(3.0));
        assert_eq!(quantile(&[], 0.5), None);
    }
}
