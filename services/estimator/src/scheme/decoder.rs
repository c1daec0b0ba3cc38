//! The receiving side of a scheme: [`Decoder`], a neighbour's replica `a_k` of `phi_k` (with
//! the adaptive schemes' steps and last bits), updated by each payload, and the checks that
//! refuse a payload or a resync state that does not fit it, changing nothing.
//!
//! Separate from the encoder because every receiver holds one per neighbour (and the encoder
//! holds one as its mirror); it is the part that takes input from the network, so the
//! validation of that input lives here with it.

use super::{Payload, SchemeKind, kernel};
use crate::error::DecodeError;
use crate::frontier;
use crate::projection::Projection;

/// The receiving side: a neighbour's replica `a_k` of `phi_k`.
#[derive(Debug, Clone, PartialEq)]
pub struct Decoder {
    kind: SchemeKind,
    sigma: f64,
    pub(super) a: Vec<f64>,
    /// The adaptive schemes' state besides `a` ([`SchemeKind::state_len`]): the steps, then
    /// (delta modulation) the last bit per coordinate (`+1`, `-1`, `0`: none yet).
    aux: Vec<f64>,
    scratch: Vec<f64>,
}

impl Decoder {
    /// A replica of a node whose reconstruction step size is `sigma`, in its initial state.
    pub fn new(kind: SchemeKind, m: usize, sigma: f64) -> Self {
        let step = sigma.clamp(frontier::MIN_STEP, frontier::MAX_STEP);
        let mut aux = vec![step; kind.state_len(m) - m];
        if aux.len() == 2 * m {
            aux[m..].fill(0.0);
        }
        Self {
            kind,
            sigma,
            a: kind.initial_replica(m),
            aux,
            scratch: Vec::with_capacity(kind.projection_rows()),
        }
    }

    pub fn kind(&self) -> SchemeKind {
        self.kind
    }

    /// The current reconstruction `a_k`.
    pub fn estimate(&self) -> &[f64] {
        &self.a
    }

    /// Replaces the replica (resync from the sender's state); the adaptive state is kept.
    pub fn set_estimate(&mut self, a: &[f64]) {
        self.a.clear();
        self.a.extend_from_slice(a);
    }

    /// Back to the initial state (a restarted sender).
    pub fn reset(&mut self) {
        *self = Self::new(self.kind, self.a.len(), self.sigma);
    }

    /// The whole state: `a`, then the adaptive steps and last bits
    /// ([`SchemeKind::state_len`] numbers): what a resync snapshot carries.
    pub fn state(&self) -> Vec<f64> {
        let mut s = self.a.clone();
        s.extend_from_slice(&self.aux);
        s
    }

    /// Replaces the whole state by a [`state`](Self::state) of the same scheme. Refuses a wrong
    /// length, a value that is not finite, a step outside the bounds or a last bit that is not
    /// `-1`, `0` or `1`, and changes nothing then.
    pub fn set_state(&mut self, state: &[f64]) -> Result<(), DecodeError> {
        let m = self.a.len();
        check_values(state, self.kind.state_len(m))?;
        let (a, aux) = state.split_at(m);
        let steps_ok = aux[..aux.len().min(m)]
            .iter()
            .all(|s| (frontier::MIN_STEP..=frontier::MAX_STEP).contains(s));
        let bits_ok = aux.len() <= m || aux[m..].iter().all(|b| [-1.0, 0.0, 1.0].contains(b));
        if !(steps_ok && bits_ok) {
            return Err(DecodeError::BadState);
        }
        self.a.copy_from_slice(a);
        self.aux.copy_from_slice(aux);
        Ok(())
    }

    pub(super) fn a_and_aux(&mut self) -> (&mut [f64], &mut [f64]) {
        (&mut self.a, &mut self.aux)
    }

    /// `a`, the steps and the last bits of a delta-modulation state.
    pub(super) fn adm_parts(&mut self) -> (&mut [f64], &mut [f64], &mut [f64]) {
        let m = self.a.len();
        let (step, last) = self.aux.split_at_mut(m);
        (&mut self.a, step, last)
    }

    /// Applies one update. On error the replica is unchanged.
    pub fn apply(&mut self, payload: &Payload, projection: &Projection) -> Result<(), DecodeError> {
        let m = self.a.len();
        let t = projection.iteration();
        let wrong = || DecodeError::WrongScheme {
            expected: self.kind.name(),
            got: payload.scheme_name(),
        };
        match (self.kind, payload) {
            (SchemeKind::NoCooperation, Payload::Nothing) => Ok(()),
            (SchemeKind::Full, Payload::Estimate(phi)) => {
                check_values(phi, m)?;
                self.a.copy_from_slice(phi);
                Ok(())
            }
            (SchemeKind::ReducedDim { r }, Payload::Projected(z)) => {
                check_values(z, r)?;
                self.scratch.clear();
                self.scratch.resize(r, 0.0);
                kernel::reduced_decode::<0, f64>(
                    &projection.view(),
                    self.sigma,
                    z,
                    &mut self.a,
                    &mut self.scratch,
                );
                Ok(())
            }
            (SchemeKind::SingleBitSign, Payload::SignBit(bit)) => {
                kernel::sign_decode::<0, f64>(&projection.view(), self.sigma, *bit, &mut self.a);
                Ok(())
            }
            (SchemeKind::SingleBitProjection, Payload::ProjectionBit(bit)) => {
                kernel::projection_decode::<0, f64>(&projection.view(), *bit, &mut self.a);
                Ok(())
            }
            (SchemeKind::PartialDiffusion { coords }, Payload::Partial(values)) => {
                check_values(values, coords)?;
                frontier::partial_apply::<f64>(t, values, &mut self.a);
                Ok(())
            }
            (SchemeKind::AdaptiveSingleBit, Payload::AdaptiveBit(bit)) => {
                let (a, step, last) = self.adm_parts();
                frontier::adm_apply::<f64>(frontier::coordinate(t, m), *bit, a, step, last);
                Ok(())
            }
            (SchemeKind::BatchedSingleBit { batch }, Payload::Batch(bits)) => {
                let n = bits.len();
                if n > batch || n as u64 > t {
                    return Err(DecodeError::WrongDimension {
                        expected: batch.min(t as usize),
                        got: n,
                    });
                }
                let (a, step, last) = self.adm_parts();
                for (i, &bit) in bits.iter().enumerate() {
                    let tau = t + 1 + i as u64 - n as u64;
                    frontier::adm_apply::<f64>(frontier::coordinate(tau, m), bit, a, step, last);
                }
                Ok(())
            }
            (
                SchemeKind::QuantizedDifferential { bits },
                Payload::Quantized { bits: b, levels },
            ) => {
                if usize::from(*b) != bits {
                    return Err(DecodeError::WrongLevel {
                        expected: bits,
                        got: usize::from(*b),
                    });
                }
                if levels.len() != m {
                    return Err(DecodeError::WrongDimension {
                        expected: m,
                        got: levels.len(),
                    });
                }
                if let Some(&l) = levels.iter().find(|&&l| u64::from(l) >> bits != 0) {
                    return Err(DecodeError::LevelOutOfRange { level: l, bits });
                }
                self.scratch.clear();
                self.scratch.extend(levels.iter().map(|&l| f64::from(l)));
                let levels = std::mem::take(&mut self.scratch);
                let (a, step) = self.a_and_aux();
                frontier::quant_apply::<f64>(t, bits, &levels, a, &mut step[..m]);
                self.scratch = levels;
                Ok(())
            }
            _ => Err(wrong()),
        }
    }
}

fn check_values(v: &[f64], expected: usize) -> Result<(), DecodeError> {
    if v.len() != expected {
        return Err(DecodeError::WrongDimension {
            expected,
            got: v.len(),
        });
    }
    if v.iter().any(|x| !x.is_finite()) {
        return Err(DecodeError::NotFinite);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scheme::tests::{projection, vector};
    use crate::scheme::{Encoder, dot};
    use approx::assert_relative_eq;
    use proptest::prelude::*;
    #[test]
    fn full_rank_reduced_dim_with_unit_sigma_reconstructs_in_one_step() {
        let m = 6;
        let kind = SchemeKind::ReducedDim { r: m };
        let phi = [0.3, -1.2, 2.5, 0.0, 4.0, -0.7];
        let p = projection(1, m, m, 0.5, true);
        let mut enc = Encoder::new(kind, m, 1.0);
        let mut dec = Decoder::new(kind, m, 1.0);
        let mut msg = Payload::Nothing;
        enc.encode(&phi, &p, &mut msg);
        dec.apply(&msg, &p).unwrap();
        for (a, b) in dec.estimate().iter().zip(&phi) {
            assert_relative_eq!(a, b, epsilon = 1e-9);
        }
    }

    #[test]
    fn decoder_rejects_bad_payloads_without_changing() {
        let m = 4;
        let p = projection(1, 2, m, 0.5, true);
        let mut dec = Decoder::new(SchemeKind::ReducedDim { r: 2 }, m, 0.5);
        let before = dec.clone();
        assert_eq!(
            dec.apply(&Payload::Projected(vec![1.0]), &p),
            Err(DecodeError::WrongDimension {
                expected: 2,
                got: 1
            })
        );
        assert_eq!(
            dec.apply(&Payload::Projected(vec![1.0, f64::NAN]), &p),
            Err(DecodeError::NotFinite)
        );
        assert!(matches!(
            dec.apply(&Payload::SignBit(true), &p),
            Err(DecodeError::WrongScheme { .. })
        ));
        assert_eq!(dec, before);
    }

    proptest! {
        /// single-bit-projection replicas stay unit-norm and land on the bit's side of c.
        #[test]
        fn projection_replica_is_unit_and_respects_the_bit(
            phis in prop::collection::vec(vector(6), 1..40),
            t0 in 1u64..10_000,
        ) {
            let kind = SchemeKind::SingleBitProjection;
            let mut enc = Encoder::new(kind, 6, 0.0);
            let mut dec = Decoder::new(kind, 6, 0.0);
            let mut msg = Payload::Nothing;
            for (i, phi) in phis.iter().enumerate() {
                let p = projection(t0 + i as u64, 1, 6, 0.1, false);
                enc.encode(phi, &p, &mut msg);
                dec.apply(&msg, &p).unwrap();
                let a = dec.estimate();
                prop_assert!((dot(a, a).sqrt() - 1.0).abs() < 1e-12);
                let Payload::ProjectionBit(bit) = msg else { unreachable!() };
                // after an update the replica is on the bit's closed half-space:
                // c^T a >= 0 for a `+` bit, c^T a <= 0 (the boundary, as in the paper) for `-`.
                let ca = p.first_row_dot(a) / p.first_row_norm_sq().sqrt();
                if bit { prop_assert!(ca >= -1e-12) } else { prop_assert!(ca <= 1e-12) }
            }
        }

        /// reduced-dim: after an update with sigma = 1 the replica satisfies C a = z exactly.
        #[test]
        fn reduced_dim_meets_the_constraint(phi in vector(6), r in 1usize..=6, t in 1u64..1000) {
            let kind = SchemeKind::ReducedDim { r };
            let p = projection(t, r, 6, 0.5, true);
            let mut enc = Encoder::new(kind, 6, 1.0);
            let mut dec = Decoder::new(kind, 6, 1.0);
            dec.set_estimate(&[1.0, -2.0, 0.5, 0.0, 3.0, 1.0]);
            let mut msg = Payload::Nothing;
            enc.encode(&phi, &p, &mut msg);
            dec.apply(&msg, &p).unwrap();
            let Payload::Projected(z) = &msg else { unreachable!() };
            let mut ca = vec![0.0; r];
            kernel::project::<0, f64>(&p.view(), dec.estimate(), &mut ca);
            for (x, y) in ca.iter().zip(z) {
                prop_assert!((x - y).abs() < 1e-8 * (1.0 + y.abs()));
            }
        }
    }
}
