//! One ATC network running one scheme, stepped one iteration at a time.
//!
//! This is the synchronous, deterministic heart of the simulator: given every node's
//! observation of iteration `t` and the shared projection of `t`, [`SchemeNetwork::step`] runs
//! adapt → encode → decode → combine for all nodes. Every neighbour of node `k` applies the same
//! payload to an identical replica, so the simulator keeps one receiver-side replica per sender
//! (and, for `single-bit-sign`, the sender's own copy separately, as a real sender would). The
//! arithmetic is the shared [`kernel`] of the scheme module, so a network of real
//! [`Encoder`](crate::scheme::Encoder)/[`Decoder`](crate::scheme::Decoder) pairs computes the
//! same numbers (a test checks it bit for bit).

use crate::frontier;
use crate::lanes::{ProjectionView, Real};
use crate::scheme::{SchemeKind, kernel};
use crate::weights::CombinationWeights;

/// Per-node parameters of a scheme (validated by the scenario).
#[derive(Debug, Clone, PartialEq)]
pub struct SchemeSpec {
    /// Column name in outputs (`full`, `reduced-dim-r2`, or a user label).
    pub label: String,
    pub kind: SchemeKind,
    /// LMS step size `mu_i` per node.
    pub mu: Vec<f64>,
    /// Reconstruction step size `sigma_k` per node (used by reduced-dim and single-bit-sign).
    pub sigma: Vec<f64>,
    /// Standard deviation of the entries of `C(t)` / `c(t)`.
    pub projection_std: f64,
}

/// State of all nodes of one network under one scheme (node-major flat arrays), for one trial
/// (`R = f64`) or four in lockstep (`R = Lanes4`).
#[derive(Debug, Clone)]
pub struct SchemeNetwork<R: Real = f64> {
    kind: SchemeKind,
    m: usize,
    mu: Vec<f64>,
    sigma: Vec<f64>,
    /// Node estimates `w_i`.
    w: Vec<R>,
    /// Intermediate estimates `phi_i`.
    phi: Vec<R>,
    /// Receiver-side replicas `a_k` (identical at every neighbour of `k`).
    replicas: Vec<R>,
    /// `single-bit-sign`, `batched-single-bit`: the senders' own replicas.
    sender_replicas: Vec<R>,
    /// The adaptive schemes: each replica's state besides `a` (node-major,
    /// `state_len - m` per node: the steps, then the last bits).
    aux: Vec<R>,
    /// `batched-single-bit`: the senders' own states besides `a` (ahead of the receivers'
    /// between batches).
    sender_aux: Vec<R>,
    /// One payload `z` (reduced-dim, partial diffusion, quantization levels) and the
    /// decoder's scratch.
    z: Vec<R>,
    scratch: Vec<R>,
}

impl<R: Real> SchemeNetwork<R> {
    /// All estimates at zero, all replicas in their initial state.
    pub fn new(spec: &SchemeSpec, nodes: usize, m: usize) -> Self {
        let kind = spec.kind;
        let replicas: Vec<R> = (0..nodes)
            .flat_map(|_| kind.initial_replica(m))
            .map(R::splat)
            .collect();
        let batched = matches!(kind, SchemeKind::BatchedSingleBit { .. });
        let sender_replicas = if kind == SchemeKind::SingleBitSign || batched {
            replicas.clone()
        } else {
            Vec::new()
        };
        let aux_len = kind.state_len(m) - m;
        let aux: Vec<R> = (0..nodes)
            .flat_map(|k| {
                (0..aux_len).map(move |i| R::splat(if i < m { spec.sigma[k] } else { 0.0 }))
            })
            .collect();
        let sender_aux = if batched { aux.clone() } else { Vec::new() };
        let r = kind.projection_rows().max(match kind {
            SchemeKind::PartialDiffusion { coords } => coords,
            SchemeKind::QuantizedDifferential { .. } => m,
            _ => 0,
        });
        Self {
            kind,
            m,
            mu: spec.mu.clone(),
            sigma: spec.sigma.clone(),
            w: vec![R::splat(0.0); nodes * m],
            phi: vec![R::splat(0.0); nodes * m],
            replicas,
            sender_replicas,
            aux,
            sender_aux,
            z: vec![R::splat(0.0); r],
            scratch: vec![R::splat(0.0); r],
        }
    }

    pub fn kind(&self) -> SchemeKind {
        self.kind
    }

    pub fn nodes(&self) -> usize {
        self.mu.len()
    }

    /// Estimate `w_i` of node `i` (0-based).
    pub fn estimate(&self, i: usize) -> &[R] {
        &self.w[i * self.m..(i + 1) * self.m]
    }

    /// The replica every neighbour of node `k` holds of its `phi_k`.
    pub fn replica(&self, k: usize) -> &[R] {
        let range = k * self.m..(k + 1) * self.m;
        if self.kind == SchemeKind::Full {
            &self.phi[range]
        } else {
            &self.replicas[range]
        }
    }

    /// One iteration. `u` holds every node's regressor (node-major, `n * m`), `d` the
    /// observations. Returns the network MSD `(1/N) sum_i ||target - w_i||^2` after combining.
    pub fn step(
        &mut self,
        weights: &CombinationWeights,
        u: &[R],
        d: &[R],
        projection: &ProjectionView<R>,
        target: &[R],
    ) -> R {
        // The same code compiled for the common small dimensions: with `m` known at compile
        // time the per-node vector loops unroll and vectorize. `0` is the general case.
        macro_rules! dispatch {
            ($($m:literal)*) => {
                match self.m {
                    $($m => self.step_for::<$m>(weights, u, d, projection, target),)*
                    _ => self.step_for::<0>(weights, u, d, projection, target),
                }
            };
        }
        dispatch!(2 3 4 5 6 8 10 12 16)
    }

    #[inline(always)]
    fn step_for<const M: usize>(
        &mut self,
        weights: &CombinationWeights,
        u: &[R],
        d: &[R],
        projection: &ProjectionView<R>,
        target: &[R],
    ) -> R {
        let m = if M == 0 { self.m } else { M };
        let kind = self.kind;
        let Self {
            mu,
            sigma,
            w,
            phi,
            replicas,
            sender_replicas,
            aux,
            sender_aux,
            z,
            scratch,
            ..
        } = self;
        let t = projection.t;
        // Adapt, then encode and apply the payload to the replica. The match is outside the
        // node loop so each scheme runs a tight loop of its own kernel.
        let nodes = w
            .chunks_exact(m)
            .zip(phi.chunks_exact_mut(m))
            .zip(u.chunks_exact(m).zip(d))
            .zip(replicas.chunks_exact_mut(m))
            .enumerate();
        match kind {
            SchemeKind::NoCooperation | SchemeKind::Full => {
                for (k, (((wk, phik), (uk, &dk)), _)) in nodes {
                    kernel::adapt::<M, R>(wk, uk, dk, mu[k], phik);
                }
            }
            SchemeKind::ReducedDim { .. } => {
                for (k, (((wk, phik), (uk, &dk)), ak)) in nodes {
                    kernel::adapt::<M, R>(wk, uk, dk, mu[k], phik);
                    kernel::reduced_encode::<M, R>(projection, phik, z);
                    kernel::reduced_decode::<M, R>(projection, sigma[k], z, ak, scratch);
                }
            }
            SchemeKind::SingleBitSign => {
                for ((k, (((wk, phik), (uk, &dk)), ak)), sk) in
                    nodes.zip(sender_replicas.chunks_exact_mut(m))
                {
                    kernel::adapt::<M, R>(wk, uk, dk, mu[k], phik);
                    let bit = kernel::sign_encode::<M, R>(projection, sigma[k], phik, sk);
                    kernel::sign_decode::<M, R>(projection, sigma[k], bit, ak);
                }
            }
            SchemeKind::SingleBitProjection => {
                for (k, (((wk, phik), (uk, &dk)), ak)) in nodes {
                    kernel::adapt::<M, R>(wk, uk, dk, mu[k], phik);
                    let bit = kernel::projection_encode::<M, R>(projection, phik);
                    kernel::projection_decode::<M, R>(projection, bit, ak);
                }
            }
            SchemeKind::PartialDiffusion { .. } => {
                for (k, (((wk, phik), (uk, &dk)), ak)) in nodes {
                    kernel::adapt::<M, R>(wk, uk, dk, mu[k], phik);
                    frontier::partial_encode::<R>(t, phik, z);
                    frontier::partial_apply::<R>(t, z, ak);
                }
            }
            // the sender's state is the receivers' (both run the same steps on the same bits)
            SchemeKind::AdaptiveSingleBit => {
                for ((k, (((wk, phik), (uk, &dk)), ak)), auxk) in
                    nodes.zip(aux.chunks_exact_mut(2 * m))
                {
                    kernel::adapt::<M, R>(wk, uk, dk, mu[k], phik);
                    let (step, last) = auxk.split_at_mut(m);
                    frontier::adm_encode::<R>(t, phik, ak, step, last);
                }
            }
            SchemeKind::QuantizedDifferential { bits } => {
                for ((k, (((wk, phik), (uk, &dk)), ak)), step) in nodes.zip(aux.chunks_exact_mut(m))
                {
                    kernel::adapt::<M, R>(wk, uk, dk, mu[k], phik);
                    frontier::quant_encode::<R>(t, bits, phik, ak, step, z);
                }
            }
            // senders run ahead; the receivers hold the state of the last batch
            SchemeKind::BatchedSingleBit { batch } => {
                for ((k, (((wk, phik), (uk, &dk)), _)), (sk, auxk)) in nodes.zip(
                    sender_replicas
                        .chunks_exact_mut(m)
                        .zip(sender_aux.chunks_exact_mut(2 * m)),
                ) {
                    kernel::adapt::<M, R>(wk, uk, dk, mu[k], phik);
                    let (step, last) = auxk.split_at_mut(m);
                    frontier::adm_encode::<R>(t, phik, sk, step, last);
                }
                if t.is_multiple_of(batch as u64) {
                    replicas.copy_from_slice(sender_replicas);
                    aux.copy_from_slice(sender_aux);
                }
            }
        }
        // Combine and measure. `full` replicas are exact copies of phi_k: read phi directly.
        let phi: &[R] = phi;
        let source: &[R] = if kind == SchemeKind::Full {
            phi
        } else {
            replicas
        };
        let mut msd = R::splat(0.0);
        for (i, wi) in w.chunks_exact_mut(m).enumerate() {
            let neighbours = weights
                .neighbour_weights(i)
                .iter()
                .map(|&(k, lambda)| (lambda, &source[k * m..(k + 1) * m]));
            kernel::combine::<M, R>(
                kind,
                weights.self_weight(i),
                &phi[i * m..(i + 1) * m],
                neighbours,
                wi,
            );
            msd = msd + kernel::squared_distance::<M, R>(wi, target);
        }
        msd / R::splat(mu.len() as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::NodeSource;
    use crate::projection::{Projection, ProjectionSource};
    use crate::scenario::Scenario;
    use crate::scheme::{Decoder, Encoder, Payload, adapt, combine};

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
}
