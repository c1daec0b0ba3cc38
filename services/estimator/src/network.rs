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
//!
//! Two additions run only when a scenario asks for them, so that the plain network stays
//! the tight loop it is: an [`Attack`] makes its nodes broadcast lies (through their
//! encoders) and leaves them out of the honest MSD, and a scheme's [`Resilience`] makes every
//! node score its neighbours' replicas on its own data and combine without the worst
//! ([`crate::resilience`]). Both work per lane, so a batch of trials computes what the single
//! trials compute.

use crate::attack::{Attack, Attacker};
use crate::frontier;
use crate::lanes::{ProjectionView, Real};
use crate::resilience::{NeighbourCosts, Resilience};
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
    /// Neighbours left out of each combination (off by default).
    pub resilience: Resilience,
}

/// The exclusions honest nodes made, counted over links and iterations: a link is one honest
/// node and one of its neighbours at one iteration (from the attack's start on, when there is
/// one; per trial lane).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Exclusions {
    /// Links to a compromised neighbour, and how many of them were left out.
    pub attacker_links: u64,
    pub attackers_excluded: u64,
    /// Links to an honest neighbour, and how many of them were left out.
    pub honest_links: u64,
    pub honest_excluded: u64,
}

impl Exclusions {
    pub fn add(&mut self, other: &Self) {
        self.attacker_links += other.attacker_links;
        self.attackers_excluded += other.attackers_excluded;
        self.honest_links += other.honest_links;
        self.honest_excluded += other.honest_excluded;
    }

    /// The fraction of links to compromised neighbours left out (`None` without any).
    pub fn attacker_fraction(&self) -> Option<f64> {
        (self.attacker_links > 0)
            .then(|| self.attackers_excluded as f64 / self.attacker_links as f64)
    }

    /// The fraction of links to honest neighbours left out (`None` without any).
    pub fn honest_fraction(&self) -> Option<f64> {
        (self.honest_links > 0).then(|| self.honest_excluded as f64 / self.honest_links as f64)
    }
}

/// The compromised nodes of a network: their liars (one per lane) and the honest mask.
#[derive(Debug, Clone)]
struct Compromised<R: Real> {
    start: u64,
    honest: Vec<bool>,
    honest_count: usize,
    /// Per node, its index among the liars (a `sensor` node is compromised but no liar).
    slot: Vec<Option<usize>>,
    liars: Vec<Vec<Attacker>>,
    /// What each liar broadcasts this iteration (`m` per liar).
    lies: Vec<R>,
    /// One lane of `phi`, of `w_o` and of the lie.
    lane: [Vec<f64>; 3],
}

impl<R: Real> Compromised<R> {
    fn new(attack: &Attack, seeds: &[u64], nodes: usize, m: usize) -> Self {
        let honest: Vec<bool> = (0..nodes).map(|k| !attack.attacks(k)).collect();
        let mut slot = vec![None; nodes];
        let mut liars = Vec::new();
        for (k, s) in slot.iter_mut().enumerate() {
            let lanes: Option<Vec<Attacker>> =
                seeds.iter().map(|&seed| attack.attacker(seed, k)).collect();
            if let Some(lanes) = lanes {
                *s = Some(liars.len());
                liars.push(lanes);
            }
        }
        Self {
            start: attack.start,
            honest_count: honest.iter().filter(|&&h| h).count(),
            honest,
            slot,
            lies: vec![R::splat(0.0); liars.len() * m],
            liars,
            lane: std::array::from_fn(|_| vec![0.0; m]),
        }
    }

    /// What node `k` broadcasts at iteration `t`: its `phi`, or its lie.
    fn send<'a>(&'a mut self, k: usize, t: u64, phi: &'a [R], target: &[R]) -> &'a [R] {
        let Some(i) = self.slot[k] else {
            return phi;
        };
        let m = phi.len();
        let Self {
            liars, lies, lane, ..
        } = self;
        let [phi_b, target_b, lie_b] = lane;
        let lie = &mut lies[i * m..(i + 1) * m];
        for (b, liar) in liars[i].iter_mut().enumerate() {
            for j in 0..m {
                phi_b[j] = phi[j].lane(b);
                target_b[j] = target[j].lane(b);
            }
            let out: &[f64] = if liar.broadcast(t, phi_b, target_b, lie_b) {
                lie_b
            } else {
                phi_b
            };
            for (x, &v) in lie.iter_mut().zip(out) {
                x.set_lane(b, v);
            }
        }
        lie
    }
}

/// The resilient combination's state: every node's costs of its neighbours, per lane.
#[derive(Debug, Clone)]
struct Resilient<R: Real> {
    exclude: usize,
    /// A neighbour is a candidate for exclusion when its cost exceeds the node's own times
    /// this ([`Resilience::margin`]).
    margin: f64,
    /// `costs[i * lanes + b]`: node `i`'s costs in lane `b`; the last slot is its own `phi`.
    costs: Vec<NeighbourCosts>,
    /// One lane of `u_i`, and of every estimate scored (the neighbours', then the node's own).
    u: Vec<f64>,
    estimates: Vec<f64>,
    worst: Vec<usize>,
    /// This node's weights this iteration (per lane: 0 for a neighbour left out).
    weights: Vec<R>,
    self_weight: R,
    exclusions: Exclusions,
}

impl<R: Real> Resilient<R> {
    fn new(resilience: Resilience, weights: &CombinationWeights, m: usize) -> Self {
        let n = weights.len();
        let degrees: Vec<usize> = (0..n).map(|i| weights.neighbour_weights(i).len()).collect();
        let max = degrees.iter().copied().max().unwrap_or(0);
        Self {
            exclude: resilience.exclude,
            margin: resilience.margin(),
            costs: degrees
                .iter()
                .flat_map(|&d| {
                    (0..R::LANES).map(move |_| NeighbourCosts::new(d + 1, resilience.window))
                })
                .collect(),
            u: vec![0.0; m],
            estimates: vec![0.0; (max + 1) * m],
            worst: Vec::with_capacity(max),
            weights: vec![R::splat(0.0); max],
            self_weight: R::splat(0.0),
            exclusions: Exclusions::default(),
        }
    }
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
        if self.resilience.is_on()
            && self.resilient.is_none()
            && self.kind != SchemeKind::NoCooperation
        {
            self.resilient = Some(Box::new(Resilient::new(self.resilience, weights, self.m)));
        }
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
            resilient,
            compromised,
            honest_msd,
            ..
        } = self;
        let t = projection.t;
        let lying = compromised.is_some();
        // Adapt, then encode and apply the payload to the replica. The match is outside the
        // node loop so each scheme runs a tight loop of its own kernel.
        let nodes = w
            .chunks_exact(m)
            .zip(phi.chunks_exact_mut(m))
            .zip(u.chunks_exact(m).zip(d))
            .zip(replicas.chunks_exact_mut(m))
            .enumerate();
        match kind {
            SchemeKind::NoCooperation => {
                for (k, (((wk, phik), (uk, &dk)), _)) in nodes {
                    kernel::adapt::<M, R>(wk, uk, dk, mu[k], phik);
                }
            }
            SchemeKind::Full => {
                for (k, (((wk, phik), (uk, &dk)), ak)) in nodes {
                    kernel::adapt::<M, R>(wk, uk, dk, mu[k], phik);
                    if lying {
                        ak.copy_from_slice(send(compromised, k, t, phik, target));
                    }
                }
            }
            SchemeKind::ReducedDim { .. } => {
                for (k, (((wk, phik), (uk, &dk)), ak)) in nodes {
                    kernel::adapt::<M, R>(wk, uk, dk, mu[k], phik);
                    let xk = send(compromised, k, t, phik, target);
                    kernel::reduced_encode::<M, R>(projection, xk, z);
                    kernel::reduced_decode::<M, R>(projection, sigma[k], z, ak, scratch);
                }
            }
            SchemeKind::SingleBitSign => {
                for ((k, (((wk, phik), (uk, &dk)), ak)), sk) in
                    nodes.zip(sender_replicas.chunks_exact_mut(m))
                {
                    kernel::adapt::<M, R>(wk, uk, dk, mu[k], phik);
                    let xk = send(compromised, k, t, phik, target);
                    let bit = kernel::sign_encode::<M, R>(projection, sigma[k], xk, sk);
                    kernel::sign_decode::<M, R>(projection, sigma[k], bit, ak);
                }
            }
            SchemeKind::SingleBitProjection => {
                for (k, (((wk, phik), (uk, &dk)), ak)) in nodes {
                    kernel::adapt::<M, R>(wk, uk, dk, mu[k], phik);
                    let xk = send(compromised, k, t, phik, target);
                    let bit = kernel::projection_encode::<M, R>(projection, xk);
                    kernel::projection_decode::<M, R>(projection, bit, ak);
                }
            }
            SchemeKind::PartialDiffusion { .. } => {
                for (k, (((wk, phik), (uk, &dk)), ak)) in nodes {
                    kernel::adapt::<M, R>(wk, uk, dk, mu[k], phik);
                    let xk = send(compromised, k, t, phik, target);
                    frontier::partial_encode::<R>(t, xk, z);
                    frontier::partial_apply::<R>(t, z, ak);
                }
            }
            // the sender's state is the receivers' (both run the same steps on the same bits)
            SchemeKind::AdaptiveSingleBit => {
                for ((k, (((wk, phik), (uk, &dk)), ak)), auxk) in
                    nodes.zip(aux.chunks_exact_mut(2 * m))
                {
                    kernel::adapt::<M, R>(wk, uk, dk, mu[k], phik);
                    let xk = send(compromised, k, t, phik, target);
                    let (step, last) = auxk.split_at_mut(m);
                    frontier::adm_encode::<R>(t, xk, ak, step, last);
                }
            }
            SchemeKind::QuantizedDifferential { bits } => {
                for ((k, (((wk, phik), (uk, &dk)), ak)), step) in nodes.zip(aux.chunks_exact_mut(m))
                {
                    kernel::adapt::<M, R>(wk, uk, dk, mu[k], phik);
                    let xk = send(compromised, k, t, phik, target);
                    frontier::quant_encode::<R>(t, bits, xk, ak, step, z);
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
                    let xk = send(compromised, k, t, phik, target);
                    let (step, last) = auxk.split_at_mut(m);
                    frontier::adm_encode::<R>(t, xk, sk, step, last);
                }
                if t.is_multiple_of(batch as u64) {
                    replicas.copy_from_slice(sender_replicas);
                    aux.copy_from_slice(sender_aux);
                }
            }
        }
        // Combine and measure. `full` replicas are exact copies of phi_k: read phi directly
        // (unless a node lies: then its replica holds the lie).
        let phi: &[R] = phi;
        let source: &[R] = if kind == SchemeKind::Full && !lying {
            phi
        } else {
            replicas
        };
        let mut msd = R::splat(0.0);
        let mut honest = R::splat(0.0);
        for (i, wi) in w.chunks_exact_mut(m).enumerate() {
            let phii = &phi[i * m..(i + 1) * m];
            let neighbours = weights.neighbour_weights(i);
            match resilient {
                Some(res) => {
                    let counted = compromised.as_deref().map_or(Some(None), |c| {
                        (c.honest[i] && t >= c.start).then_some(Some(&c.honest[..]))
                    });
                    let sample = (&u[i * m..(i + 1) * m], d[i]);
                    res.choose::<M>(i, kind, weights, sample, (phii, wi), source, counted);
                    let kept = neighbours
                        .iter()
                        .zip(&res.weights)
                        .map(|(&(k, _), &lambda)| (lambda, &source[k * m..(k + 1) * m]));
                    let self_weight = res.self_weight;
                    kernel::combine_weighted::<M, R>(kind, self_weight, phii, kept, wi);
                }
                None => {
                    let all = neighbours
                        .iter()
                        .map(|&(k, lambda)| (lambda, &source[k * m..(k + 1) * m]));
                    kernel::combine::<M, R>(kind, weights.self_weight(i), phii, all, wi);
                }
            }
            let e = kernel::squared_distance::<M, R>(wi, target);
            msd = msd + e;
            if compromised.as_deref().is_none_or(|c| c.honest[i]) {
                honest = honest + e;
            }
        }
        let nodes = R::splat(mu.len() as f64);
        *honest_msd = match compromised.as_deref() {
            Some(c) => honest / R::splat(c.honest_count as f64),
            None => msd / nodes,
        };
        msd / nodes
    }
}

/// What node `k` broadcasts: its `phi`, or the lie of a compromised node.
#[inline(always)]
fn send<'a, R: Real>(
    compromised: &'a mut Option<Box<Compromised<R>>>,
    k: usize,
    t: u64,
    phi: &'a [R],
    target: &[R],
) -> &'a [R] {
    match compromised {
        Some(c) => c.send(k, t, phi, target),
        None => phi,
    }
}

impl<R: Real> Resilient<R> {
    /// Scores node `i`'s neighbours on its sample `(u, d)` (every lane) and sets
    /// `self_weight` and `weights` for its combination: its `F` worst neighbours among those
    /// scoring worse than its own `phi` get weight 0, the others share the node's weights
    /// renormalized. `counted`: `None` when this node's exclusions are not counted, else the
    /// honest mask (`None` inside: no attack, every neighbour honest).
    #[allow(clippy::too_many_arguments)]
    fn choose<const M: usize>(
        &mut self,
        i: usize,
        kind: SchemeKind,
        weights: &CombinationWeights,
        (u, d): (&[R], R),
        (phi, own): (&[R], &[R]),
        source: &[R],
        counted: Option<Option<&[bool]>>,
    ) {
        let m = phi.len();
        let neighbours = weights.neighbour_weights(i);
        let degree = neighbours.len();
        let self_weight = weights.self_weight(i);
        let scale = kernel::combine_scale::<M, R>(kind, phi);
        let Self {
            exclude,
            margin,
            costs,
            u: u_b,
            estimates,
            worst,
            weights: out,
            self_weight: self_out,
            exclusions,
        } = self;
        for b in 0..R::LANES {
            for (x, y) in u_b.iter_mut().zip(u) {
                *x = y.lane(b);
            }
            let scale_b = scale.lane(b);
            for (j, &(k, _)) in neighbours.iter().enumerate() {
                let a = &source[k * m..(k + 1) * m];
                for (x, y) in estimates[j * m..(j + 1) * m].iter_mut().zip(a) {
                    *x = scale_b * y.lane(b);
                }
            }
            for (x, y) in estimates[degree * m..(degree + 1) * m].iter_mut().zip(own) {
                *x = y.lane(b);
            }
            let cost = &mut costs[i * R::LANES + b];
            cost.record(u_b, d.lane(b), estimates.chunks_exact(m).take(degree + 1));
            let own = cost.cost(degree);
            let cost: &NeighbourCosts = cost;
            let bar = own * *margin;
            cost.worst(*exclude, |j| j < degree && cost.cost(j) > bar, worst);
            let norm = self_weight
                + neighbours
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| !worst.contains(j))
                    .map(|(_, &(_, l))| l)
                    .sum::<f64>();
            self_out.set_lane(b, self_weight / norm);
            for (j, (&(k, lambda), o)) in neighbours.iter().zip(out.iter_mut()).enumerate() {
                let excluded = worst.contains(&j);
                o.set_lane(b, if excluded { 0.0 } else { lambda / norm });
                if let Some(mask) = counted {
                    let honest = mask.is_none_or(|h| h[k]);
                    match (honest, excluded) {
                        (true, e) => {
                            exclusions.honest_links += 1;
                            exclusions.honest_excluded += u64::from(e);
                        }
                        (false, e) => {
                            exclusions.attacker_links += 1;
                            exclusions.attackers_excluded += u64::from(e);
                        }
                    }
                }
            }
        }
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
