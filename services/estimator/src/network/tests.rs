//! The test of the simulator's network: bit for bit the same as a network of real encoders
//! and decoders exchanging payloads.

use super::*;
use crate::data::NodeSource;
use crate::projection::{Projection, ProjectionSource};
use crate::scenario::Scenario;
use crate::scheme::{Decoder, Encoder, Payload, adapt, combine};
use crate::weights::CombinationWeights;

/// The network with one real `Encoder` per node and one real `Decoder` per directed link,
/// exchanging `Payload`s, as the networked nodes do.
struct LinkedNetwork {
    kind: SchemeKind,
    m: usize,
    w: Vec<Vec<f64>>,
    encoders: Vec<Encoder>,
    /// decoders[i][j]: node i's replica of its j-th neighbour.
    decoders: Vec<Vec<Decoder>>,
}

impl LinkedNetwork {
    fn new(spec: &SchemeSpec, weights: &CombinationWeights, m: usize) -> Self {
        let n = weights.len();
        Self {
            kind: spec.kind,
            m,
            w: vec![vec![0.0; m]; n],
            encoders: (0..n)
                .map(|k| Encoder::new(spec.kind, m, spec.sigma[k]))
                .collect(),
            decoders: (0..n)
                .map(|i| {
                    weights
                        .neighbour_weights(i)
                        .iter()
                        .map(|&(k, _)| Decoder::new(spec.kind, m, spec.sigma[k]))
                        .collect()
                })
                .collect(),
        }
    }

    #[allow(clippy::needless_range_loop)] // parallel per-node arrays, indexed by node
    fn step(
        &mut self,
        spec: &SchemeSpec,
        weights: &CombinationWeights,
        u: &[f64],
        d: &[f64],
        p: &Projection,
    ) {
        let m = self.m;
        let n = self.w.len();
        let mut phi = vec![vec![0.0; m]; n];
        let mut sent = vec![Payload::Nothing; n];
        for k in 0..n {
            adapt(
                &self.w[k],
                &u[k * m..(k + 1) * m],
                d[k],
                spec.mu[k],
                &mut phi[k],
            );
            self.encoders[k].encode(&phi[k], p, &mut sent[k]);
        }
        for i in 0..n {
            for (j, &(k, _)) in weights.neighbour_weights(i).iter().enumerate() {
                self.decoders[i][j].apply(&sent[k], p).unwrap();
            }
            let neighbours = weights
                .neighbour_weights(i)
                .iter()
                .zip(&self.decoders[i])
                .map(|(&(_, lambda), dec)| (lambda, dec.estimate()));
            combine(
                self.kind,
                weights.self_weight(i),
                &phi[i],
                neighbours,
                &mut self.w[i],
            );
        }
    }
}

#[test]
fn simulator_network_equals_linked_encoders_and_decoders() {
    let mut scenario = Scenario::paper_fig4();
    scenario.schemes.extend(Scenario::paper_fig3().schemes);
    let template = scenario.schemes[0].clone();
    for kind in [
        SchemeKind::AdaptiveSingleBit,
        SchemeKind::QuantizedDifferential { bits: 2 },
        SchemeKind::QuantizedDifferential { bits: 5 },
        SchemeKind::PartialDiffusion { coords: 1 },
        SchemeKind::PartialDiffusion { coords: 4 },
        SchemeKind::BatchedSingleBit { batch: 1 },
        SchemeKind::BatchedSingleBit { batch: 7 },
    ] {
        scenario.schemes.push(SchemeSpec {
            label: kind.to_string(),
            kind,
            sigma: vec![0.02; template.mu.len()],
            ..template.clone()
        });
    }
    let (n, m) = (scenario.nodes(), scenario.dimension());
    let seed = 3;
    let draw = scenario.data.draw_trial(n, seed);
    let source = ProjectionSource::new(seed);
    for spec in &scenario.schemes {
        let mut fast = SchemeNetwork::new(spec, n, m);
        let mut linked = LinkedNetwork::new(spec, &scenario.weights, m);
        let mut sources: Vec<NodeSource> = (0..n)
            .map(|k| NodeSource::new(seed, k, &scenario.data, draw.noise_variance[k]))
            .collect();
        let (mut u, mut d, mut g) = (vec![0.0; n * m], vec![0.0; n], Vec::new());
        let mut p = Projection::none();
        let rows = spec.kind.projection_rows();
        for t in 1..=150 {
            for (k, src) in sources.iter_mut().enumerate() {
                d[k] = src.sample(t, &draw.target, &mut u[k * m..(k + 1) * m]);
            }
            p.set_iteration(t);
            if rows > 0 {
                source.fill_standard(t, rows, m, &mut g);
                p.refill(
                    &g,
                    rows,
                    m,
                    spec.projection_std,
                    matches!(spec.kind, SchemeKind::ReducedDim { .. }),
                );
                p.set_iteration(t);
            }
            fast.step(&scenario.weights, &u, &d, &p.view(), &draw.target);
            linked.step(spec, &scenario.weights, &u, &d, &p);
        }
        for i in 0..n {
            assert_eq!(
                fast.estimate(i),
                &linked.w[i][..],
                "{} node {}",
                spec.label,
                i + 1
            );
        }
    }
}
