//! What the observer session knows of the nodes: their latest telemetry and a bounded
//! history of `(seq, msd)`, their liveliness, filled from zenoh callbacks (never a queue that
//! someone must drain, so a test that stops reading cannot stall zenoh); and the queries and
//! waits on it.

use std::collections::VecDeque;
use std::ops::RangeInclusive;
use std::sync::{Mutex, MutexGuard};
use std::time::Duration;

use diffusion_proto::pb;

use crate::{Harness, HarnessError, POLL, db};

/// What the observer knows of one node.
#[derive(Debug, Clone, Default)]
pub(crate) struct View {
    pub latest: Option<pb::Telemetry>,
    /// `(seq, msd)` of the current incarnation, oldest first, bounded.
    pub history: VecDeque<(u64, f64)>,
    /// Its liveliness token is present.
    pub alive: bool,
    /// Reports received from it, every incarnation.
    pub received: u64,
}

#[derive(Debug)]
pub(crate) struct Observed {
    pub views: Vec<View>,
    pub capacity: usize,
}

impl Observed {
    pub fn telemetry(&mut self, t: pb::Telemetry) {
        let Some(view) = (t.sender as usize)
            .checked_sub(1)
            .and_then(|i| self.views.get_mut(i))
        else {
            return;
        };
        view.received += 1;
        // a seq going back means the node restarted: its history starts again
        if view.latest.as_ref().is_some_and(|l| t.seq < l.seq) {
            view.history.clear();
        }
        // every iteration since the previous report (a trace that does not check is a lie:
        // the report's own (seq, msd) still counts)
        let series = diffusion_proto::telemetry::msd_series(&t)
            .unwrap_or_else(|_| t.msd.map(|m| vec![(t.seq, m)]).unwrap_or_default());
        for point in series {
            if view.history.back().is_some_and(|&(s, _)| point.0 <= s) {
                continue;
            }
            if view.history.len() >= self.capacity {
                view.history.pop_front();
            }
            view.history.push_back(point);
        }
        view.latest = Some(t);
    }
}

pub(crate) fn lock(observed: &Mutex<Observed>) -> MutexGuard<'_, Observed> {
    observed.lock().unwrap_or_else(|e| e.into_inner())
}

impl Harness {
    /// Per node: whether the observer sees its liveliness token.
    pub fn alive(&self) -> Vec<bool> {
        lock(&self.observed).views.iter().map(|v| v.alive).collect()
    }

    /// Per node: the latest telemetry the observer received (of its current incarnation).
    pub fn latest(&self) -> Vec<Option<pb::Telemetry>> {
        lock(&self.observed)
            .views
            .iter()
            .map(|v| v.latest.clone())
            .collect()
    }

    /// The latest telemetry of node `k`.
    pub fn telemetry(&self, k: usize) -> Option<pb::Telemetry> {
        lock(&self.observed)
            .views
            .get(k)
            .and_then(|v| v.latest.clone())
    }

    /// Telemetry reports the observer received from node `k`, all its incarnations (compare
    /// with [`NodeReport::telemetry_reports`]).
    pub fn reports_received(&self, k: usize) -> u64 {
        lock(&self.observed).views.get(k).map_or(0, |v| v.received)
    }

    /// The last iteration node `k` reported (0: nothing yet).
    pub fn iteration(&self, k: usize) -> u64 {
        self.telemetry(k).map_or(0, |t| t.seq)
    }

    /// The `(seq, msd)` telemetry samples of node `k`'s current incarnation, oldest first
    /// (at most [`HarnessConfig::history`]; telemetry lost on the way is simply absent).
    pub fn history(&self, k: usize) -> Vec<(u64, f64)> {
        lock(&self.observed)
            .views
            .get(k)
            .map(|v| v.history.iter().copied().collect())
            .unwrap_or_default()
    }

    /// Network MSD in dB: the mean over running nodes of their latest MSD (linear), in dB;
    /// `None` until every running node reported one.
    pub fn network_msd_db(&self) -> Option<f64> {
        let running: Vec<usize> = (0..self.nodes()).filter(|&k| self.is_running(k)).collect();
        let o = lock(&self.observed);
        let msd: Option<Vec<f64>> = running
            .iter()
            .map(|&k| o.views[k].latest.as_ref().and_then(|t| t.msd))
            .collect();
        let msd = msd.filter(|m| !m.is_empty())?;
        Some(db(msd.iter().sum::<f64>() / msd.len() as f64))
    }

    /// The MSD (linear) of `nodes` averaged over their telemetry with seq in `seqs`: each
    /// node's samples are averaged, then the nodes (so every node weighs the same whatever
    /// telemetry was lost). `None` if a node has no sample there.
    pub fn mean_msd(&self, nodes: &[usize], seqs: RangeInclusive<u64>) -> Option<f64> {
        let o = lock(&self.observed);
        let mut total = 0.0;
        for &k in nodes {
            let (sum, count) = o
                .views
                .get(k)?
                .history
                .iter()
                .filter(|(s, _)| seqs.contains(s))
                .fold((0.0, 0usize), |(sum, n), (_, m)| (sum + m, n + 1));
            if count == 0 {
                return None;
            }
            total += sum / count as f64;
        }
        (!nodes.is_empty()).then(|| total / nodes.len() as f64)
    }

    /// Polls `pred` every 10 ms until it holds, or fails after `timeout`.
    pub async fn wait_until(
        &self,
        mut pred: impl FnMut(&Self) -> bool,
        timeout: Duration,
    ) -> Result<(), HarnessError> {
        let deadline = tokio::time::Instant::now() + timeout;
        loop {
            if pred(self) {
                return Ok(());
            }
            if tokio::time::Instant::now() >= deadline {
                return Err(HarnessError::Timeout(timeout));
            }
            tokio::time::sleep(POLL).await;
        }
    }

    /// Waits until every running node's task has ended (with `iterations` set).
    pub async fn wait_finished(&self, timeout: Duration) -> Result<(), HarnessError> {
        self.wait_until(
            |h| (0..h.nodes()).all(|k| !h.is_running(k) || h.is_finished(k)),
            timeout,
        )
        .await
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn telemetry(sender: u32, seq: u64, msd: f64) -> pb::Telemetry {
        pb::Telemetry {
            sender,
            seq,
            msd: Some(msd),
            ..pb::Telemetry::default()
        }
    }

    #[test]
    fn history_is_bounded_and_starts_again_when_a_node_restarts() {
        let mut o = Observed {
            views: vec![View::default(); 2],
            capacity: 3,
        };
        for seq in 1..=5 {
            o.telemetry(telemetry(2, seq, seq as f64));
        }
        o.telemetry(telemetry(3, 1, 1.0)); // not a node: ignored
        o.telemetry(telemetry(0, 1, 1.0));
        let h: Vec<_> = o.views[1].history.iter().copied().collect();
        assert_eq!(h, vec![(3, 3.0), (4, 4.0), (5, 5.0)]);
        assert!(o.views[0].latest.is_none());
        o.telemetry(telemetry(2, 1, 9.0)); // restarted
        let h: Vec<_> = o.views[1].history.iter().copied().collect();
        assert_eq!(h, vec![(1, 9.0)]);
        assert_eq!(o.views[1].latest.as_ref().map(|t| t.seq), Some(1));
    }
}
