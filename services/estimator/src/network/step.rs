//! One iteration of a [`SchemeNetwork`]: the step dispatched on the dimension, then each
//! scheme's tight adapt-encode-decode loop, the combination and the MSD.

use crate::frontier;
use crate::lanes::{ProjectionView, Real};
use crate::scheme::{SchemeKind, kernel};
use crate::weights::CombinationWeights;

use super::SchemeNetwork;
use super::compromised::send;
use super::resilient::Resilient;

impl<R: Real> SchemeNetwork<R> {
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
