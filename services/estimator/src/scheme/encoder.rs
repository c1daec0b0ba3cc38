//! The sending side of a scheme: [`Encoder`] turns `phi_k` into the iteration's [`Payload`],
//! keeping, for the schemes whose encoding depends on the receivers' state, its own copy of
//! that state (a mirror [`Decoder`]), and for `batched-single-bit` the bits not sent yet.
//!
//! Separate from the decoder: it owns the sender-only state (mirror, pending bits, level
//! buffer); the receiving side is the decoder alone.

use super::{Decoder, Payload, SchemeKind, kernel};
use crate::frontier;
use crate::projection::Projection;

/// The sending side of a scheme at node `k`.
#[derive(Debug, Clone, PartialEq)]
pub struct Encoder {
    kind: SchemeKind,
    sigma: f64,
    /// The schemes whose encoding depends on the receivers' state (`single-bit-sign` and the
    /// adaptive ones, [`SchemeKind::sender_keeps_replica`]): the sender's copy of that whole
    /// state (for `batched-single-bit`, as of this iteration, ahead of the receivers by the
    /// bits not sent yet).
    mirror: Option<Decoder>,
    /// `quantized-differential`: the levels as numbers, before they go into the payload.
    levels: Vec<f64>,
    /// `batched-single-bit`: the bits coded since the last batch.
    pending: Vec<bool>,
}

impl Encoder {
    /// An encoder for a node whose reconstruction step size is `sigma` (the `sigma_k` its
    /// neighbours use for it; the initial step of the adaptive schemes).
    pub fn new(kind: SchemeKind, m: usize, sigma: f64) -> Self {
        let mirror = kind
            .sender_keeps_replica()
            .then(|| Decoder::new(kind, m, sigma));
        Self {
            kind,
            sigma,
            mirror,
            pending: Vec::new(),
            levels: Vec::new(),
        }
    }

    pub fn kind(&self) -> SchemeKind {
        self.kind
    }

    /// Encodes `phi` with the projection of this iteration into `out` (reusing its buffer).
    pub fn encode(&mut self, phi: &[f64], projection: &Projection, out: &mut Payload) {
        let t = projection.iteration();
        *out = match self.kind {
            SchemeKind::NoCooperation => Payload::Nothing,
            SchemeKind::Full => {
                let mut v = out.take_buffer();
                v.clear();
                v.extend_from_slice(phi);
                Payload::Estimate(v)
            }
            SchemeKind::ReducedDim { r } => {
                let mut v = out.take_buffer();
                v.clear();
                v.resize(r, 0.0);
                kernel::reduced_encode::<0, f64>(&projection.view(), phi, &mut v);
                Payload::Projected(v)
            }
            SchemeKind::SingleBitSign => {
                let d = self
                    .mirror
                    .as_mut()
                    .expect("single-bit-sign keeps a mirror");
                Payload::SignBit(kernel::sign_encode::<0, f64>(
                    &projection.view(),
                    self.sigma,
                    phi,
                    &mut d.a,
                ))
            }
            SchemeKind::SingleBitProjection => {
                Payload::ProjectionBit(kernel::projection_encode::<0, f64>(&projection.view(), phi))
            }
            SchemeKind::PartialDiffusion { coords } => {
                let mut v = out.take_buffer();
                v.clear();
                v.resize(coords, 0.0);
                frontier::partial_encode::<f64>(t, phi, &mut v);
                Payload::Partial(v)
            }
            SchemeKind::AdaptiveSingleBit => {
                let d = self
                    .mirror
                    .as_mut()
                    .expect("adaptive schemes keep a mirror");
                let (a, step, last) = d.adm_parts();
                Payload::AdaptiveBit(frontier::adm_encode::<f64>(t, phi, a, step, last))
            }
            SchemeKind::BatchedSingleBit { batch } => {
                let d = self
                    .mirror
                    .as_mut()
                    .expect("adaptive schemes keep a mirror");
                let (a, step, last) = d.adm_parts();
                self.pending
                    .push(frontier::adm_encode::<f64>(t, phi, a, step, last));
                if t.is_multiple_of(batch as u64) {
                    Payload::Batch(std::mem::take(&mut self.pending))
                } else {
                    Payload::Batch(Vec::new())
                }
            }
            SchemeKind::QuantizedDifferential { bits } => {
                let d = self
                    .mirror
                    .as_mut()
                    .expect("adaptive schemes keep a mirror");
                // both buffers reused from one iteration to the next
                let mut sent = match std::mem::replace(out, Payload::Nothing) {
                    Payload::Quantized { levels, .. } => levels,
                    _ => Vec::new(),
                };
                let m = phi.len();
                self.levels.clear();
                self.levels.resize(m, 0.0);
                let (a, step) = d.a_and_aux();
                frontier::quant_encode::<f64>(t, bits, phi, a, &mut step[..m], &mut self.levels);
                sent.clear();
                sent.extend(self.levels.iter().map(|&l| l as u16));
                Payload::Quantized {
                    bits: bits as u8,
                    levels: sent,
                }
            }
        };
    }

    /// The sender-side replica (`single-bit-sign` and the adaptive schemes), equal to every
    /// neighbour's replica (`batched-single-bit`: equal to it after each batch, ahead between).
    pub fn replica(&self) -> Option<&[f64]> {
        self.mirror.as_ref().map(Decoder::estimate)
    }

    /// Replaces the sender-side replica (switch, resync, restart; adaptive steps restart from
    /// `sigma`, as at the receivers); ignored by stateless schemes.
    pub fn set_replica(&mut self, replica: &[f64]) {
        if let Some(d) = &mut self.mirror {
            *d = Decoder::new(self.kind, replica.len(), self.sigma);
            d.set_estimate(replica);
        }
        self.pending.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scheme::tests::{projection, vector};
    use proptest::prelude::*;
    proptest! {
        /// The schemes whose sender keeps the receivers' state (single-bit-sign, the adaptive
        /// ones): the sender's state equals every receiver's whatever it sends (`a`, and the
        /// steps and last bits: the whole state a resync carries), and a receiver built from
        /// that state by `set_state` is the same decoder.
        #[test]
        fn stateful_senders_and_receivers_agree(
            phis in prop::collection::vec(vector(5), 1..60),
            sigma in 0.001f64..1.0,
            bits in 2usize..=8,
            t0 in 0u64..10_000,
        ) {
            for kind in [
                SchemeKind::SingleBitSign,
                SchemeKind::AdaptiveSingleBit,
                SchemeKind::QuantizedDifferential { bits },
            ] {
                prop_assert!(kind.sender_keeps_replica());
                let mut enc = Encoder::new(kind, 5, sigma);
                let mut receivers = vec![Decoder::new(kind, 5, sigma); 3];
                let mut msg = Payload::Nothing;
                for (i, phi) in phis.iter().enumerate() {
                    let p = projection(t0 + i as u64, 1, 5, 0.1, false);
                    enc.encode(phi, &p, &mut msg);
                    prop_assert_eq!(msg.bits(), kind.payload_bits(5));
                    for r in &mut receivers {
                        r.apply(&msg, &p).unwrap();
                    }
                }
                let mirror = enc.mirror.as_ref().unwrap();
                for r in &receivers {
                    prop_assert_eq!(r.state(), mirror.state());
                }
                let mut copy = Decoder::new(kind, 5, sigma);
                copy.set_state(&receivers[0].state()).unwrap();
                prop_assert_eq!(copy.state(), receivers[0].state());
                // and it decodes the next update to the same state
                let p = projection(t0 + phis.len() as u64, 1, 5, 0.1, false);
                enc.encode(&phis[0], &p, &mut msg);
                copy.apply(&msg, &p).unwrap();
                receivers[0].apply(&msg, &p).unwrap();
                prop_assert_eq!(copy.state(), receivers[0].state());
            }
        }

        /// batched-single-bit: after every batch the receivers hold exactly the sender's
        /// state, and that is the state `adaptive-single-bit` reaches on the same phis; a
        /// batch carries the bits of the iterations since the last one.
        #[test]
        fn batches_deliver_the_adaptive_bits(
            phis in prop::collection::vec(vector(4), 1..60),
            batch in 1usize..=9,
            sigma in 0.001f64..1.0,
        ) {
            let kind = SchemeKind::BatchedSingleBit { batch };
            let mut enc = Encoder::new(kind, 4, sigma);
            let mut adaptive = Encoder::new(SchemeKind::AdaptiveSingleBit, 4, sigma);
            let mut dec = Decoder::new(kind, 4, sigma);
            let (mut msg, mut other) = (Payload::Nothing, Payload::Nothing);
            let mut sent = 0;
            for (i, phi) in phis.iter().enumerate() {
                let t = i as u64 + 1;
                let p = projection(t, 1, 4, 0.1, false);
                enc.encode(phi, &p, &mut msg);
                adaptive.encode(phi, &p, &mut other);
                // a held payload does not go on the wire
                if !msg.is_held() {
                    dec.apply(&msg, &p).unwrap();
                }
                sent += msg.bits();
                if t.is_multiple_of(batch as u64) {
                    prop_assert_eq!(sent, t);
                    prop_assert_eq!(dec.estimate(), enc.replica().unwrap());
                    prop_assert_eq!(dec.estimate(), adaptive.replica().unwrap());
                } else {
                    prop_assert_eq!(msg.bits(), 0);
                }
            }
        }
    }
}
