//! Encoded bytes per update: the network of `NodeCore`s stepped without any transport (each
//! node's payload delivered to its neighbours, then combined), every update built into the
//! `WireUpdate` a node publishes and encoded, so the payloads and seq values are real.

use anyhow::{Result, bail};
use diffusion_estimator::Scenario;
use diffusion_estimator::node::NodeCore;
use diffusion_proto::WireUpdate;

/// Sizes of one scheme's updates.
#[derive(Debug, Clone)]
pub struct Bytes {
    pub label: String,
    pub sent: bool,
    pub stateful: bool,
    /// Information bits per update (reals count 64).
    pub payload_bits: u64,
    /// Updates measured: nodes × iterations.
    pub updates: u64,
    /// Mean, min and max encoded bytes of an update without keyframe.
    pub mean: f64,
    pub min: usize,
    pub max: usize,
    /// Mean encoded bytes of an update carrying a keyframe (stateful schemes).
    pub keyframe_mean: Option<f64>,
    /// Mean over all updates with a keyframe every `keyframe_every` updates (what a node
    /// publishes by default).
    pub amortised: f64,
}

/// Steps scheme `scheme` of `scenario` for `iterations` iterations (seq 1..=iterations).
pub fn measure(
    scenario: &Scenario,
    scheme: usize,
    seed: u64,
    iterations: u64,
    keyframe_every: u64,
) -> Result<Bytes> {
    let n = scenario.nodes();
    let mut cores: Vec<NodeCore> = (0..n)
        .map(|i| NodeCore::new(scenario, scheme, i, seed))
        .collect();
    let sent = cores[0].cooperates();
    let stateful = cores[0].stateful();
    let (mut plain_sum, mut min, mut max) = (0u64, usize::MAX, 0usize);
    let (mut keyframe_sum, mut keyframes, mut actual_sum) = (0u64, 0u64, 0u64);
    let mut payload_bits = 0;
    let mut updates = Vec::with_capacity(n);
    for _ in 0..iterations {
        updates.clear();
        for (i, core) in cores.iter_mut().enumerate() {
            let (seq, payload) = core.adapt_and_encode();
            payload_bits = payload.bits();
            let mut update = WireUpdate {
                sender: i as u32 + 1,
                seq,
                config_version: 0,
                payload,
                keyframe: None,
            };
            let bytes = update.encode_to_vec();
            if WireUpdate::decode(&bytes).ok().as_ref() != Some(&update) {
                bail!(
                    "{}: update {seq} of node {} does not round-trip",
                    scenario.schemes[scheme].label,
                    i + 1
                );
            }
            plain_sum += bytes.len() as u64;
            min = min.min(bytes.len());
            max = max.max(bytes.len());
            // the node's rule (services/node shell): a keyframe every K updates of a stateful scheme
            if keyframe_every > 0 && stateful && seq.is_multiple_of(keyframe_every) {
                update.keyframe = Some(core.snapshot().1);
                let with = update.encode_to_vec().len() as u64;
                keyframe_sum += with;
                keyframes += 1;
                actual_sum += with;
            } else {
                actual_sum += bytes.len() as u64;
            }
            updates.push(update);
        }
        if sent {
            for (i, core) in cores.iter_mut().enumerate() {
                for &k in scenario.topology.neighbours(i) {
                    let u = &updates[k];
                    if let Err(e) = core.receive(k, u.seq, &u.payload) {
                        bail!(
                            "node {} receiving update {} of node {}: {e}",
                            i + 1,
                            u.seq,
                            k + 1
                        );
                    }
                }
            }
        }
        for core in &mut cores {
            core.combine();
        }
    }
    let count = n as u64 * iterations;
    if count == 0 {
        bail!("no updates to measure");
    }
    Ok(Bytes {
        label: scenario.schemes[scheme].label.clone(),
        sent,
        stateful,
        payload_bits,
        updates: count,
        mean: plain_sum as f64 / count as f64,
        min,
        max,
        keyframe_mean: (keyframes > 0).then(|| keyframe_sum as f64 / keyframes as f64),
        amortised: actual_sum as f64 / count as f64,
    })
}
