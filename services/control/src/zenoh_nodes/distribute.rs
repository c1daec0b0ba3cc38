//! The config push: [`Nodes::apply`](crate::nodes::Nodes::apply) publishes a version until every
//! live node acknowledged it, and the reconciliation task resends it to nodes left behind.

use std::sync::Arc;
use std::time::Duration;

use prost::Message;
use zenoh::bytes::ZBytes;
use zenoh::pubsub::Publisher;

use super::shared::Shared;
use super::{RECONCILE_MAX_PERIOD, REPUBLISH_PERIOD, ZenohNodes, to_proto};
use crate::config::Versioned;
use crate::nodes::ApplyOutcome;
use crate::validate::ValidConfig;

impl ZenohNodes {
    pub(super) async fn distribute(
        &self,
        config: Arc<Versioned<ValidConfig>>,
        timeout: Duration,
    ) -> ApplyOutcome {
        let start = tokio::time::Instant::now();
        let deadline = start + timeout;
        let version = config.version;
        let bytes = ZBytes::from(to_proto(&config).encode_to_vec());
        // a node this version revokes is never waited for (whatever holds its certificate)
        let revoked: Vec<bool> = (1..=self.shared.lock().len())
            .map(|k| {
                config
                    .config
                    .config()
                    .revoked
                    .contains(&format!("node-{k}"))
            })
            .collect();
        // Current first: a node that (re)joins from now on fetches this version.
        self.shared.set_current(config, bytes.clone());
        // Subscribed before the first look, so no change after it is missed.
        let mut changed = self.shared.changed.subscribe();
        let mut waited = vec![false; revoked.len()];

        let mut next_publish = start;
        let mut publications = 0u32;
        let complete = loop {
            let now = tokio::time::Instant::now();
            if now >= next_publish {
                if let Err(e) = self.publisher.put(bytes.clone()).await {
                    tracing::warn!(version, "publishing the config failed: {e}");
                }
                publications += 1;
                next_publish = now + REPUBLISH_PERIOD;
            }
            let complete = {
                let nodes = self.shared.lock();
                let mut complete = true;
                for ((w, seen), revoked) in waited.iter_mut().zip(nodes.iter()).zip(&revoked) {
                    *w |= seen.alive() && !revoked;
                    complete &= !*w || seen.has_applied(version);
                }
                complete
            };
            if complete || tokio::time::Instant::now() >= deadline {
                break complete;
            }
            tokio::select! {
                _ = changed.changed() => {}
                _ = tokio::time::sleep_until(next_publish.min(deadline)) => {}
            }
        };
        let mut outcome = ApplyOutcome::default();
        for (i, (w, seen)) in waited.iter().zip(self.shared.lock().iter()).enumerate() {
            let id = i + 1;
            if seen.has_applied(version) {
                outcome.applied.push(id);
            } else if *w {
                outcome.pending.push(id);
            } else {
                outcome.not_live.push(id);
            }
        }
        tracing::debug!(
            version,
            complete,
            publications,
            elapsed_ms = start.elapsed().as_millis() as u64,
            ?outcome,
            "distributed"
        );
        outcome
    }
}

/// Sends the current version again while a live node runs an older one (module docs, item 5).
pub(super) async fn reconcile(shared: Arc<Shared>, publisher: Arc<Publisher<'static>>) {
    let mut tick = tokio::time::interval(REPUBLISH_PERIOD);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut period = REPUBLISH_PERIOD;
    let mut next = tokio::time::Instant::now();
    let mut last_version = None;
    loop {
        tick.tick().await;
        let (config, bytes) = shared.current();
        let version = config.version;
        if last_version != Some(version) {
            last_version = Some(version);
            period = REPUBLISH_PERIOD;
        }
        let behind: Vec<usize> = shared
            .lock()
            .iter()
            .enumerate()
            .filter(|(_, s)| s.alive() && s.running < version)
            .map(|(i, _)| i + 1)
            .collect();
        let now = tokio::time::Instant::now();
        if behind.is_empty() {
            period = REPUBLISH_PERIOD;
            next = now;
            continue;
        }
        if now < next {
            continue;
        }
        tracing::debug!(
            version,
            ?behind,
            "nodes behind the current version: republished"
        );
        if let Err(e) = publisher.put(bytes).await {
            tracing::warn!(version, "republishing the config failed: {e}");
        }
        next = now + period;
        period = (period * 2).min(RECONCILE_MAX_PERIOD);
    }
}
