//! The event logs: `events/config` once per configuration version, and node departures on
//! `events/nodes` (first reports, restarts and version switches are logged with the telemetry),
//! revocations among them.

use std::collections::BTreeSet;

use diffusion_proto::WireConfig;
use rerun::{TextLog, TextLogLevel};

use super::Logger;
use crate::entities;

/// Largest number of configuration versions remembered (the oldest are forgotten).
const MAX_VERSIONS: usize = 4096;

impl Logger {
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
        // the revoked set of the newest version: who was revoked or taken back since
        if self.versions.last() == Some(&c.version) {
            self.revoked_changed(c, wall);
        }
        true
    }

    /// Logs the identities that configuration `c` revokes or takes back, against the last
    /// version logged, on `events/nodes`; a revoked node's telemetry is no longer counted.
    fn revoked_changed(&mut self, c: &WireConfig, wall: f64) {
        let now: BTreeSet<String> = c.revoked.iter().cloned().collect();
        let added: Vec<String> = now.difference(&self.revoked).cloned().collect();
        let back: Vec<String> = self.revoked.difference(&now).cloned().collect();
        self.revoked = now;
        let v = c.version;
        let lines = back
            .iter()
            .map(|name| {
                let text = format!("{name} is no longer revoked (configuration version {v})");
                (text, TextLogLevel::INFO)
            })
            .chain(added.iter().map(|name| {
                let text = format!(
                    "{name} revoked (configuration version {v}): the nodes drop what it sends, the routers refuse its certificate"
                );
                (text, TextLogLevel::WARN)
            }));
        for (text, level) in lines.collect::<Vec<_>>() {
            let r = self.rec.log(
                entities::EVENTS_NODES,
                &TextLog::new(text).with_level(level),
            );
            self.check(r);
        }
        for name in &added {
            let node = name
                .strip_prefix("node-")
                .and_then(|k| k.parse::<usize>().ok());
            if let Some(k) = node {
                self.node_left(k, "its identity was revoked", wall);
            }
        }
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
