//! One ATC network running one scheme, stepped one iteration at a time.
//!
//! This is the synchronous, deterministic heart of both the simulator and the lockstep
//! networked mode: given every node's observation of iteration `t` and the shared projection of
//! `t`, [`SchemeNetwork::step`] runs adapt → encode → decode → combine for all nodes. Because
//! every neighbour of node `k` applies the same payload to identical replicas, the simulator
//! keeps one receiver-side replica per sender (a real [`Decoder`], fed the real payload); the
//! networked node keeps one per neighbour and gets the same numbers.

use crate::projection::Projection;
use crate::scheme::{Decoder, Encoder, Payload, SchemeKind, adapt, combine, squared_distance};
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

/// State of all nodes of one network under one scheme.
#[derive(Debug, Clone)]
pub struct SchemeNetwork {
    kind: SchemeKind,
    m: usize,
    mu: Vec<f64>,
    /// Node estimates `w_i`, node-major (`n * m`).
    w: Vec<f64>,
    /// Intermediate estimates `phi_i`, node-major.
    phi: Vec<f64>,
    encoders: Vec<Encoder>,
    decoders: Vec<Decoder>,
    payloads: Vec<Payload>,
}

impl SchemeNetwork {
    /// All estimates at zero, all replicas in their initial state.
    pub fn new(spec: &SchemeSpec, nodes: usize, m: usize) -> Self {
        let kind = spec.kind;
        Self {
            kind,
            m,
            mu: spec.mu.clone(),
            w: vec![0.0; nodes * m],
            phi: vec![0.0; nodes * m],
            encoders: (0..nodes)
                .map(|k| Encoder::new(kind, m, spec.sigma[k]))
                .collect(),
            decoders: (0..nodes)
                .map(|k| Decoder::new(kind, m, spec.sigma[k]))
                .collect(),
            payloads: vec![Payload::Nothing; nodes],
        }
    }

    pub fn kind(&self) -> SchemeKind {
        self.kind
    }

    pub fn nodes(&self) -> usize {
        self.mu.len()
    }

    /// Estimate `w_i` of node `i` (0-based).
    pub fn estimate(&self, i: usize) -> &[f64] {
        &self.w[i * self.m..(i + 1) * self.m]
    }

    /// The replica all neighbours of node `k` hold of its `phi_k`.
    pub fn replica(&self, k: usize) -> &[f64] {
        self.decoders[k].estimate()
    }

    /// One iteration. `u` holds every node's regressor (node-major, `n * m`), `d` the
    /// observations. Returns the network MSD `(1/N) sum_i ||target - w_i||^2` after combining.
    pub fn step(
        &mut self,
        weights: &CombinationWeights,
        u: &[f64],
        d: &[f64],
        projection: &Projection,
        target: &[f64],
    ) -> f64 {
        let m = self.m;
        let kind = self.kind;
        let Self {
            mu,
            w,
            phi,
            encoders,
            decoders,
            payloads,
            ..
        } = self;
        // Adapt, then (for the compressed schemes) encode and apply the payload to the replica.
        let exchanges = kind.cooperates() && kind != SchemeKind::Full;
        let nodes = w
            .chunks_exact(m)
            .zip(phi.chunks_exact_mut(m))
            .zip(u.chunks_exact(m).zip(d));
        for (k, ((wk, phik), (uk, &dk))) in nodes.enumerate() {
            adapt(wk, uk, dk, mu[k], phik);
            if exchanges {
                encoders[k].encode(phik, projection, &mut payloads[k]);
                // A payload made by our own encoder always decodes.
                let _ = decoders[k].apply(&payloads[k], projection);
            }
        }
        // Combine and measure.
        let phi: &[f64] = phi;
        let mut msd = 0.0;
        for (i, wi) in w.chunks_exact_mut(m).enumerate() {
            let neighbours = weights.neighbour_weights(i).iter().map(|&(k, lambda)| {
                // `full` replicas are exact copies of phi_k: read phi_k directly.
                let a = if kind == SchemeKind::Full {
                    &phi[k * m..(k + 1) * m]
                } else {
                    decoders[k].estimate()
                };
                (lambda, a)
            });
            combine(
                kind,
                weights.self_weight(i),
                &phi[i * m..(i + 1) * m],
                neighbours,
                wi,
            );
            msd += squared_distance(wi, target);
        }
        msd / self.mu.len() as f64
    }
}
