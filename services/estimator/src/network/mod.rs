//! One ATC network running one scheme, stepped one iteration at a time.
//!
//! This is the synchronous, deterministic heart of the simulator: given every node's
//! observation of iteration `t` and the shared projection of `t`, [`SchemeNetwork::step`] runs
//! adapt → encode → decode → combine for all nodes. Every neighbour of node `k` applies the same
//! payload to an identical replica, so the simulator keeps one receiver-side replica per sender
//! (and, for `single-bit-sign`, the sender's own copy separately, as a real sender would). The
//! arithmetic is the shared [`kernel`](crate::scheme::kernel) of the scheme module, so a
//! network of real [`Encoder`](crate::scheme::Encoder)/[`Decoder`](crate::scheme::Decoder)
//! pairs computes the same numbers (a test checks it bit for bit).
//!
//! Two additions run only when a scenario asks for them, so that the plain network stays
//! the tight loop it is: an [`Attack`] makes its nodes broadcast lies (through their
//! encoders) and leaves them out of the honest MSD, and a scheme's [`Resilience`] makes every
//! node score its neighbours' replicas on its own data and combine without the worst
//! ([`crate::resilience`]). Both work per lane, so a batch of trials computes what the single
//! trials compute.

// One idea per file:
// * `step`: one iteration of the whole network (adapt, encode, decode, combine, measure);
// * `compromised`: an attack's liars and what each node broadcasts;
// * `resilient`: the resilient combination's state and choice, and the exclusions it counts;
// * `tests`: the network against linked real encoders and decoders.

mod compromised;
mod resilient;
mod step;
#[cfg(test)]
mod tests;

pub use resilient::Exclusions;

use crate::attack::Attack;
use crate::lanes::Real;
use crate::resilience::Resilience;
use crate::scheme::SchemeKind;
use compromised::Compromised;
use resilient::Resilient;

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
    /// Neighbours left out of each combination (off by default).
    pub resilience: Resilience,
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
    resilience: Resilience,
    /// Created at the first step (it needs the graph) when the resilience is on.
    resilient: Option<Box<Resilient<R>>>,
    compromised: Option<Box<Compromised<R>>>,
    /// The MSD over the honest nodes at the last step (the network's without an attack).
    honest_msd: R,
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
            resilience: spec.resilience,
            resilient: None,
            compromised: None,
            honest_msd: R::splat(0.0),
        }
    }

    /// The same network with `attack`'s nodes compromised; lane `b` of its liars draws under
    /// the trial seed `seeds[b]` (one seed per lane).
    pub fn with_attack(mut self, attack: &Attack, seeds: &[u64]) -> Self {
        debug_assert_eq!(seeds.len(), R::LANES);
        self.compromised = Some(Box::new(Compromised::new(
            attack,
            seeds,
            self.mu.len(),
            self.m,
        )));
        self
    }

    /// The MSD over the honest nodes after the last step (the network MSD without an attack).
    pub fn honest_msd(&self) -> R {
        self.honest_msd
    }

    /// The exclusions made so far (all zero with the resilience off).
    pub fn exclusions(&self) -> Exclusions {
        self.resilient
            .as_ref()
            .map_or_else(Exclusions::default, |r| r.exclusions)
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
        if self.kind == SchemeKind::Full && self.compromised.is_none() {
            &self.phi[range]
        } else {
            &self.replicas[range]
        }
    }
}
