//! What one node sends at one iteration: [`Payload`], one variant per scheme, and what can be
//! read off it without decoding (its scheme, length, bits, the iterations it carries, whether
//! it is held).
//!
//! Separate from the encoder and the decoder because it is the boundary between them and the
//! wire: the proto crate frames it and the input limits check it, neither needing a coder.

use super::BITS_PER_REAL;

/// What one node sends at one iteration.
#[derive(Debug, Clone, PartialEq)]
pub enum Payload {
    /// `no-cooperation`: nothing is sent.
    Nothing,
    /// `full`: the whole `phi_k`.
    Estimate(Vec<f64>),
    /// `reduced-dim`: `z_k = C(t) phi_k`.
    Projected(Vec<f64>),
    /// `single-bit-sign`: `sign(c^T (phi_k - a_k)) >= 0`.
    SignBit(bool),
    /// `single-bit-projection`: `sign(c^T phi_k) >= 0`.
    ProjectionBit(bool),
    /// `adaptive-single-bit`: `phi_k[j] >= a_k[j]` for this iteration's coordinate `j`.
    AdaptiveBit(bool),
    /// `quantized-differential`: one level in `0..2^bits` per coordinate.
    Quantized { bits: u8, levels: Vec<u16> },
    /// `partial-diffusion`: this iteration's coordinates of `phi_k`.
    Partial(Vec<f64>),
    /// `batched-single-bit`: the adaptive bits of the iterations ending with this one since the
    /// last batch (empty between batches).
    Batch(Vec<bool>),
}

impl Payload {
    /// The scheme name this payload belongs to.
    pub fn scheme_name(&self) -> &'static str {
        match self {
            Self::Nothing => "no-cooperation",
            Self::Estimate(_) => "full",
            Self::Projected(_) => "reduced-dim",
            Self::SignBit(_) => "single-bit-sign",
            Self::ProjectionBit(_) => "single-bit-projection",
            Self::AdaptiveBit(_) => "adaptive-single-bit",
            Self::Quantized { .. } => "quantized-differential",
            Self::Partial(_) => "partial-diffusion",
            Self::Batch(_) => "batched-single-bit",
        }
    }

    /// How many numbers (values, levels or bits) the payload carries.
    pub fn values_len(&self) -> usize {
        match self {
            Self::Nothing => 0,
            Self::SignBit(_) | Self::ProjectionBit(_) | Self::AdaptiveBit(_) => 1,
            Self::Estimate(v) | Self::Projected(v) | Self::Partial(v) => v.len(),
            Self::Quantized { levels, .. } => levels.len(),
            // a batch is one bit per iteration, not per coordinate
            Self::Batch(_) => 0,
        }
    }

    /// `batched-single-bit` between batches: its bits are held, nothing is sent.
    pub fn is_held(&self) -> bool {
        matches!(self, Self::Batch(bits) if bits.is_empty())
    }

    /// The sender's iterations this payload carries, ending with its own: the batch's bits for
    /// `batched-single-bit`, one for every other payload.
    pub fn iterations(&self) -> u64 {
        match self {
            Self::Batch(bits) => bits.len() as u64,
            _ => 1,
        }
    }

    /// Information bits carried.
    pub fn bits(&self) -> u64 {
        match self {
            Self::Nothing => 0,
            Self::Estimate(v) | Self::Projected(v) | Self::Partial(v) => {
                v.len() as u64 * BITS_PER_REAL
            }
            Self::SignBit(_) | Self::ProjectionBit(_) | Self::AdaptiveBit(_) => 1,
            Self::Quantized { bits, levels } => levels.len() as u64 * u64::from(*bits),
            Self::Batch(b) => b.len() as u64,
        }
    }

    /// A reusable buffer for a vector payload, reusing this payload's allocation if it has one.
    pub(super) fn take_buffer(&mut self) -> Vec<f64> {
        match std::mem::replace(self, Self::Nothing) {
            Self::Estimate(v) | Self::Projected(v) | Self::Partial(v) => v,
            _ => Vec::new(),
        }
    }
}
