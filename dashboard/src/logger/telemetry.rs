//! Per-report logging: a telemetry report is checked (never trusted), fed to
//! `network/msd_db`, and its per-node series (MSD trace, estimate, step series) logged or thinned.

use diffusion_proto::pb;
use rerun::{Scalars, TextLog, TextLogLevel};

use super::{Logger, Outcome, Refusal};
use crate::entities::{self, db};

impl Logger {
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
        // (no allocation per report unless something is revoked)
        if !self.revoked.is_empty() && self.revoked.contains(&format!("node-{k}")) {
            return Outcome::Refused(Refusal::Revoked);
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
        node.estimate.clear();
        node.estimate.extend_from_slice(&t.estimate);
        if let Some(msd) = t.msd {
            node.msd_db = Some(db(msd));
            self.topology_dirty = true;
        }
        let due = node
            .last_logged
            .is_none_or(|(s, _)| seq >= s.saturating_add(self.policy.node_every))
            && (restarted || wall - node.logged_wall >= self.policy.node_period.as_secs_f64());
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
        let trace = if self.policy.node_trace { series } else { &[] };
        for &(s, msd) in trace.iter().filter(|(s, _)| *s < seq) {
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
        node.logged_wall = wall;
        if logged_any || previous.is_none() {
            node.steps = Some((seq, values));
        } else if let Some((at, _)) = previous {
            node.steps = Some((at, values));
        }
    }
}
