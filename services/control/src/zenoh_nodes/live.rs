//! [`Nodes`] for [`ZenohNodes`]: `apply` is the config push (`distribute.rs`); `live` is the
//! per-node records as [`NodeLive`], with what this service cannot trust in them.

use std::sync::Arc;
use std::time::{Duration, Instant};

use super::ZenohNodes;
use crate::config::Versioned;
use crate::nodes::{ApplyFuture, NodeLive, Nodes};
use crate::validate::ValidConfig;

impl Nodes for ZenohNodes {
    fn apply(&self, config: Arc<Versioned<ValidConfig>>, timeout: Duration) -> ApplyFuture<'_> {
        Box::pin(self.distribute(config, timeout))
    }

    fn live(&self) -> Vec<NodeLive> {
        let now = Instant::now();
        let issued = self.shared.issued();
        let current = self.current();
        let topology = &current.config.base().topology;
        let nodes = self.shared.lock();
        let n = nodes.len().min(topology.len());
        nodes
            .iter()
            .enumerate()
            .filter(|(_, s)| s.heard)
            .map(|(i, s)| {
                let mut live = NodeLive::new(i + 1);
                live.alive = s.alive();
                live.config_version = s.running;
                live.last_seen_secs = s
                    .last_seen
                    .map_or(0.0, |t| now.saturating_duration_since(t).as_secs_f64());
                if s.running > issued {
                    live.problems.push(format!(
                        "runs configuration {} which this control service never issued (its newest is {issued})",
                        s.running
                    ));
                }
                live.problems.extend(s.distrust.clone());
                if let Some(t) = &s.telemetry {
                    live.seq = t.seq;
                    live.msd = t.msd;
                    live.payload_bits_sent = t.payload_bits_sent;
                    live.encoded_bytes_sent = t.encoded_bytes_sent;
                    live.published_bytes = t
                        .encoded_bytes_sent
                        .saturating_add(t.telemetry_bytes_sent)
                        .saturating_add(t.ack_bytes_sent);
                    live.published_bytes_per_iteration = (t.seq > 0)
                        .then(|| live.published_bytes as f64 / t.seq as f64);
                    live.updates_received = t.updates_received;
                    live.updates_dropped = t.updates_dropped;
                    live.updates_rejected = t.updates_rejected;
                    live.resyncs = t.resyncs;
                    live.updates_sent = t.updates_sent;
                    live.exclusions = t.exclusions;
                    live.certificate_expires_unix =
                        (t.certificate_expires_unix > 0).then_some(t.certificate_expires_unix);
                    for &k in t.excluded.iter().take(n) {
                        let k = k as usize;
                        if (1..=n).contains(&k) && topology.are_linked(i, k - 1) {
                            live.excluded.push(k);
                        } else {
                            live.problems.push(format!(
                                "reports leaving out node {k}, which is not its neighbour"
                            ));
                            break;
                        }
                    }
                }
                live
            })
            .collect()
    }
}
