//! The subscriber callbacks: liveliness, `ConfigAck` and `Telemetry` samples into the per-node
//! records (each takes the mutex briefly and never blocks; module docs).

use std::time::Instant;

use diffusion_proto::pb;
use prost::Message;
use zenoh::sample::{Sample, SampleKind};

use super::MAX_NODE_MESSAGE_BYTES;
use super::seen::distrust;
use super::shared::Shared;

impl Shared {
    pub(super) fn on_alive(&self, sample: &Sample) {
        let mut nodes = self.lock();
        let n = nodes.len();
        let Some(i) = self.index(self.keys.alive_id(sample.key_expr().as_str()), n) else {
            return;
        };
        let seen = &mut nodes[i];
        match sample.kind() {
            SampleKind::Put => {
                seen.tokens = seen.tokens.saturating_add(1);
                seen.heard = true;
                seen.last_seen = Some(Instant::now());
            }
            SampleKind::Delete => seen.tokens = seen.tokens.saturating_sub(1),
        }
        drop(nodes);
        self.bump();
    }

    pub(super) fn on_ack(&self, sample: &Sample) {
        let key = sample.key_expr().as_str();
        let Some(ack) = decode::<pb::ConfigAck>(sample) else {
            tracing::debug!(key, "ignored a malformed ConfigAck");
            return;
        };
        let mut nodes = self.lock();
        let n = nodes.len();
        let Some(i) = self.index(self.keys.node_id(key), n) else {
            return;
        };
        if ack.node as usize != i + 1 {
            tracing::debug!(
                key,
                node = ack.node,
                "ignored a ConfigAck naming another node"
            );
            return;
        }
        let seen = &mut nodes[i];
        seen.heard = true;
        seen.last_seen = Some(Instant::now());
        let issued = self.issued();
        let newer = seen.acknowledge(ack.version, issued);
        drop(nodes);
        if newer {
            tracing::debug!(node = i + 1, version = ack.version, seq = ack.seq, "ack");
            self.bump();
        }
    }

    pub(super) fn on_telemetry(&self, sample: &Sample) {
        let key = sample.key_expr().as_str();
        let Some(t) = decode::<pb::Telemetry>(sample) else {
            tracing::debug!(key, "ignored malformed telemetry");
            return;
        };
        let mut nodes = self.lock();
        let n = nodes.len();
        let Some(i) = self.index(self.keys.node_id(key), n) else {
            return;
        };
        if t.sender as usize != i + 1 {
            tracing::debug!(
                key,
                sender = t.sender,
                "ignored telemetry naming another node"
            );
            return;
        }
        let issued = self.issued();
        let seen = &mut nodes[i];
        seen.heard = true;
        seen.last_seen = Some(Instant::now());
        let newer = seen.acknowledge(t.config_version, issued);
        seen.distrust = distrust(&t);
        seen.telemetry = Some(t);
        drop(nodes);
        if newer {
            self.bump();
        }
    }
}

fn decode<M: Message + Default>(sample: &Sample) -> Option<M> {
    let payload = sample.payload();
    if payload.len() > MAX_NODE_MESSAGE_BYTES {
        return None;
    }
    M::decode(&*payload.to_bytes()).ok()
}
