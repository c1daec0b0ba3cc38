//! The exchange schemes of DESIGN §1 as encoder/decoder pairs.
//!
//! An [`Encoder`] turns a node's intermediate estimate `phi_k` into a [`Payload`] (what goes on
//! the wire); a [`Decoder`] at a neighbour updates its replica `a_k` of `phi_k` from that payload.
//! The combination step ([`combine`]) then mixes `phi_i` with the replicas. All of it is pure
//! and deterministic: the only randomness is the shared [`Projection`] of the iteration.
//!
//! | scheme | payload | decoder |
//! |---|---|---|
//! | `no-cooperation` | nothing | none (`w_i = phi_i`) |
//! | `full` | `phi_k` | `a_k = phi_k` |
//! | `reduced-dim` (r) | `z = C phi_k` | NLMS `a += sigma C^T (C C^T)^-1 (z - C a)` |
//! | `single-bit-sign` | `sign(c^T (phi_k - a_k))` | sign-LMS `a += sigma sign c` (sender keeps the same replica) |
//! | `single-bit-projection` | `sign(c^T phi_k)` | project unit `a` onto the half-sphere, renormalize |
//!
//! `sign(0)` is `+1`, as in the paper. `sigma` is always the *sender's* reconstruction step
//! size `sigma_k`, so all neighbours of `k` keep identical replicas.

use std::fmt;

use crate::error::{ConfigError, DecodeError};
use crate::projection::Projection;

/// Bits of one transmitted real number (`f64`).
pub const BITS_PER_REAL: u64 = 64;

/// Which exchange scheme a network runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SchemeKind {
    NoCooperation,
    Full,
    ReducedDim { r: usize },
    SingleBitSign,
    SingleBitProjection,
}

impl SchemeKind {
    /// The scheme's name without parameters (`reduced-dim`).
    pub fn name(self) -> &'static str {
        match self {
            Self::NoCooperation => "no-cooperation",
            Self::Full => "full",
            Self::ReducedDim { .. } => "reduced-dim",
            Self::SingleBitSign => "single-bit-sign",
            Self::SingleBitProjection => "single-bit-projection",
        }
    }

    /// Parses a scheme name; `r` is required for (and only used by) `reduced-dim`.
    pub fn parse(name: &str, r: Option<usize>) -> Result<Self, ConfigError> {
        Ok(match name {
            "no-cooperation" => Self::NoCooperation,
            "full" => Self::Full,
            "reduced-dim" => Self::ReducedDim {
                r: r.ok_or_else(|| ConfigError::out_of_range("reduced-dim r", "given", "nothing"))?,
            },
            "single-bit-sign" => Self::SingleBitSign,
            "single-bit-projection" => Self::SingleBitProjection,
            other => return Err(ConfigError::UnknownScheme(other.to_string())),
        })
    }

    /// Information bits a node sends per iteration (payload, not wire framing).
    pub fn payload_bits(self, m: usize) -> u64 {
        match self {
            Self::NoCooperation => 0,
            Self::Full => m as u64 * BITS_PER_REAL,
            Self::ReducedDim { r } => r as u64 * BITS_PER_REAL,
            Self::SingleBitSign | Self::SingleBitProjection => 1,
        }
    }

    /// Rows of the projection the scheme needs each iteration (0: none).
    pub fn projection_rows(self) -> usize {
        match self {
            Self::NoCooperation | Self::Full => 0,
            Self::ReducedDim { r } => r,
            Self::SingleBitSign | Self::SingleBitProjection => 1,
        }
    }

    /// Whether neighbours exchange anything at all.
    pub fn cooperates(self) -> bool {
        self != Self::NoCooperation
    }

    /// Initial replica of a neighbour's `phi`: the first basis vector for the projection
    /// scheme (its replicas are unit vectors), zero otherwise.
    pub fn initial_replica(self, m: usize) -> Vec<f64> {
        let mut a = vec![0.0; m];
        if self == Self::SingleBitProjection && m > 0 {
            a[0] = 1.0;
        }
        a
    }
}

impl fmt::Display for SchemeKind {
    /// The column name used in outputs: `reduced-dim-r<r>` for reduced dimension.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::ReducedDim { r } => write!(f, "reduced-dim-r{r}"),
            other => f.write_str(other.name()),
        }
    }
}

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
        }
    }

    /// Information bits carried.
    pub fn bits(&self) -> u64 {
        match self {
            Self::Nothing => 0,
            Self::Estimate(v) | Self::Projected(v) => v.len() as u64 * BITS_PER_REAL,
            Self::SignBit(_) | Self::ProjectionBit(_) => 1,
        }
    }

    /// A reusable buffer for a vector payload, reusing this payload's allocation if it has one.
    fn take_buffer(&mut self) -> Vec<f64> {
        match std::mem::replace(self, Self::Nothing) {
            Self::Estimate(v) | Self::Projected(v) => v,
            _ => Vec::new(),
        }
    }
}

/// `a^T b`.
#[inline(always)]
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    kernel::dot::<0, f64>(a, b)
}

/// `||a - b||^2`.
#[inline(always)]
pub fn squared_distance(a: &[f64], b: &[f64]) -> f64 {
    kernel::squared_distance::<0, f64>(a, b)
}

/// The per-scheme arithmetic on plain slices. [`Encoder`], [`Decoder`] and the simulator's
/// [`SchemeNetwork`](crate::network::SchemeNetwork) all call these, so every path computes the
/// same numbers.
///
/// Every function is generic over the number type `R` ([`Real`]: `f64` for one trial, or
/// [`Lanes`](crate::lanes::Lanes) for several trials in lockstep) and takes the dimension as a
/// const parameter `M`: `0` means "the length of the slices"; the simulator instantiates the
/// common small dimensions, for which the vector loops unroll completely. The operations and
/// their order are the same for every `R` and `M`, so all instantiations agree bit for bit.
pub mod kernel {
    use crate::lanes::{ProjectionView, Real};

    /// `x` with its length fixed to `M` at compile time (`M = 0`: unchanged).
    #[inline(always)]
    pub fn fixed<const M: usize, R>(x: &[R]) -> &[R] {
        if M > 0 { &x[..M] } else { x }
    }

    /// Mutable [`fixed`].
    #[inline(always)]
    pub fn fixed_mut<const M: usize, R>(x: &mut [R]) -> &mut [R] {
        if M > 0 { &mut x[..M] } else { x }
    }

    /// `a^T b`, summed in two interleaved halves (shorter dependency chains than a serial sum).
    #[inline(always)]
    pub fn dot<const M: usize, R: Real>(a: &[R], b: &[R]) -> R {
        let (a, b) = (fixed::<M, R>(a), fixed::<M, R>(b));
        let (mut even, mut odd) = (R::splat(0.0), R::splat(0.0));
        let mut pairs_a = a.chunks_exact(2);
        let mut pairs_b = b.chunks_exact(2);
        for (x, y) in (&mut pairs_a).zip(&mut pairs_b) {
            even = even + x[0] * y[0];
            odd = odd + x[1] * y[1];
        }
        if let ([x], [y]) = (pairs_a.remainder(), pairs_b.remainder()) {
            even = even + *x * *y;
        }
        even + odd
    }

    /// `||a - b||^2`, summed like [`dot`].
    #[inline(always)]
    pub fn squared_distance<const M: usize, R: Real>(a: &[R], b: &[R]) -> R {
        let (a, b) = (fixed::<M, R>(a), fixed::<M, R>(b));
        let (mut even, mut odd) = (R::splat(0.0), R::splat(0.0));
        let mut pairs_a = a.chunks_exact(2);
        let mut pairs_b = b.chunks_exact(2);
        for (x, y) in (&mut pairs_a).zip(&mut pairs_b) {
            even = even + (x[0] - y[0]) * (x[0] - y[0]);
            odd = odd + (x[1] - y[1]) * (x[1] - y[1]);
        }
        if let ([x], [y]) = (pairs_a.remainder(), pairs_b.remainder()) {
            even = even + (*x - *y) * (*x - *y);
        }
        even + odd
    }

    /// `x += alpha y`.
    #[inline(always)]
    pub fn axpy<const M: usize, R: Real>(alpha: R, y: &[R], x: &mut [R]) {
        for (xj, yj) in fixed_mut::<M, R>(x).iter_mut().zip(fixed::<M, R>(y)) {
            *xj = *xj + alpha * *yj;
        }
    }

    /// `out = C x`, one dot product per row of `C`.
    #[inline(always)]
    pub fn project<const M: usize, R: Real>(
        projection: &ProjectionView<R>,
        x: &[R],
        out: &mut [R],
    ) {
        for (l, o) in out.iter_mut().enumerate() {
            *o = dot::<M, R>(projection.row(l), x);
        }
    }

    /// LMS adaptation `phi = w + mu u (d - u^T w)`; returns the a-priori error `e = d - u^T w`.
    #[inline(always)]
    pub fn adapt<const M: usize, R: Real>(w: &[R], u: &[R], d: R, mu: f64, phi: &mut [R]) -> R {
        let e = d - dot::<M, R>(u, w);
        let g = R::splat(mu) * e;
        let (w, u) = (fixed::<M, R>(w), fixed::<M, R>(u));
        for ((p, wj), uj) in fixed_mut::<M, R>(phi).iter_mut().zip(w).zip(u) {
            *p = *wj + g * *uj;
        }
        e
    }

    /// ATC combination, see [`super::combine`].
    #[inline(always)]
    pub fn combine<'a, const M: usize, R: Real>(
        kind: super::SchemeKind,
        self_weight: f64,
        phi: &[R],
        neighbours: impl IntoIterator<Item = (f64, &'a [R])>,
        w: &mut [R],
    ) {
        let (phi, w) = (fixed::<M, R>(phi), fixed_mut::<M, R>(w));
        if kind == super::SchemeKind::NoCooperation {
            w.copy_from_slice(phi);
            return;
        }
        let scale = if kind == super::SchemeKind::SingleBitProjection {
            dot::<M, R>(phi, phi).sqrt()
        } else {
            R::splat(1.0)
        };
        let lambda_ii = R::splat(self_weight);
        w.iter_mut()
            .zip(phi)
            .for_each(|(wj, pj)| *wj = lambda_ii * *pj);
        for (lambda, a) in neighbours {
            axpy::<M, R>(scale * R::splat(lambda), a, w);
        }
    }

    /// `sign` as a number: `+1` where the mask is set, `-1` elsewhere.
    #[inline(always)]
    fn bit_value<R: Real>(bit: R::Mask) -> R {
        R::select(bit, R::splat(1.0), R::splat(-1.0))
    }

    /// `reduced-dim` sender: `z = C phi`.
    #[inline(always)]
    pub fn reduced_encode<const M: usize, R: Real>(
        projection: &ProjectionView<R>,
        phi: &[R],
        z: &mut [R],
    ) {
        project::<M, R>(projection, phi, z);
    }

    /// `reduced-dim` receiver (NLMS): `a += sigma C^T (C C^T)^-1 (z - C a)`; `scratch` holds
    /// `r` values.
    #[inline(always)]
    pub fn reduced_decode<const M: usize, R: Real>(
        projection: &ProjectionView<R>,
        sigma: f64,
        z: &[R],
        a: &mut [R],
        scratch: &mut [R],
    ) {
        let a = fixed_mut::<M, R>(a);
        let m = a.len();
        project::<M, R>(projection, a, scratch);
        for (l, (s, zl)) in scratch.iter().zip(z).enumerate() {
            axpy::<M, R>(
                R::splat(sigma) * (*zl - *s),
                &projection.gain[l * m..(l + 1) * m],
                a,
            );
        }
    }

    /// `single-bit-sign` sender: the bit `sign(c^T (phi - a)) >= 0`, and the sender's replica
    /// `a` takes the same sign-LMS step as every receiver's.
    #[inline(always)]
    pub fn sign_encode<const M: usize, R: Real>(
        projection: &ProjectionView<R>,
        sigma: f64,
        phi: &[R],
        a: &mut [R],
    ) -> R::Mask {
        let c = projection.first_row();
        let bit = (dot::<M, R>(c, phi) - dot::<M, R>(c, a)).non_negative();
        sign_decode::<M, R>(projection, sigma, bit, a);
        bit
    }

    /// `single-bit-sign` receiver: `a += sigma sign c`.
    #[inline(always)]
    pub fn sign_decode<const M: usize, R: Real>(
        projection: &ProjectionView<R>,
        sigma: f64,
        bit: R::Mask,
        a: &mut [R],
    ) {
        axpy::<M, R>(
            R::splat(sigma) * bit_value::<R>(bit),
            projection.first_row(),
            a,
        );
    }

    /// `single-bit-projection` sender: the bit `sign(c^T phi) >= 0`.
    #[inline(always)]
    pub fn projection_encode<const M: usize, R: Real>(
        projection: &ProjectionView<R>,
        phi: &[R],
    ) -> R::Mask {
        dot::<M, R>(projection.first_row(), phi).non_negative()
    }

    /// `single-bit-projection` receiver: if `a` is on the wrong side of `c`, project it onto the
    /// hyperplane `c^T a = 0` (the paper's `gamma = 2` case) and renormalize.
    #[inline(always)]
    pub fn projection_decode<const M: usize, R: Real>(
        projection: &ProjectionView<R>,
        bit: R::Mask,
        a: &mut [R],
    ) {
        let c = projection.first_row();
        let ca = dot::<M, R>(c, a);
        // ||a - alpha c||^2 = ||a||^2 - (c^T a)^2 / ||c||^2 with alpha = c^T a / ||c||^2.
        let alpha = ca / projection.first_row_norm_sq;
        let norm_sq = dot::<M, R>(a, a) - ca * alpha;
        // a parallel to c (probability zero) leaves nothing to normalize: keep a.
        let update = R::mask_and(
            R::mask_ne(ca.non_negative(), bit),
            norm_sq.finite_above(1e-300),
        );
        if !R::any(update) {
            return;
        }
        // In place: lanes that do not update keep `a` exactly (select) and are scaled by 1.
        let a = fixed_mut::<M, R>(a);
        let minus_alpha = R::splat(0.0) - alpha;
        for (aj, cj) in a.iter_mut().zip(fixed::<M, R>(c)) {
            *aj = R::select(update, *aj + minus_alpha * *cj, *aj);
        }
        let inv = R::select(
            update,
            R::splat(1.0) / dot::<M, R>(a, a).sqrt(),
            R::splat(1.0),
        );
        for aj in a.iter_mut() {
            *aj = *aj * inv;
        }
    }
}

/// The sending side of a scheme at node `k`.
#[derive(Debug, Clone, PartialEq)]
pub struct Encoder {
    kind: SchemeKind,
    sigma: f64,
    /// `single-bit-sign` only: the sender's copy of the replica its neighbours hold.
    replica: Vec<f64>,
}

impl Encoder {
    /// An encoder for a node whose reconstruction step size is `sigma` (the `sigma_k` its
    /// neighbours use for it).
    pub fn new(kind: SchemeKind, m: usize, sigma: f64) -> Self {
        let replica = if kind == SchemeKind::SingleBitSign {
            kind.initial_replica(m)
        } else {
            Vec::new()
        };
        Self {
            kind,
            sigma,
            replica,
        }
    }

    pub fn kind(&self) -> SchemeKind {
        self.kind
    }

    /// Encodes `phi` with the projection of this iteration into `out` (reusing its buffer).
    pub fn encode(&mut self, phi: &[f64], projection: &Projection, out: &mut Payload) {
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
            SchemeKind::SingleBitSign => Payload::SignBit(kernel::sign_encode::<0, f64>(
                &projection.view(),
                self.sigma,
                phi,
                &mut self.replica,
            )),
            SchemeKind::SingleBitProjection => {
                Payload::ProjectionBit(kernel::projection_encode::<0, f64>(&projection.view(), phi))
            }
        };
    }

    /// The sender-side replica (`single-bit-sign`), equal to every neighbour's replica.
    pub fn replica(&self) -> Option<&[f64]> {
        (self.kind == SchemeKind::SingleBitSign).then_some(self.replica.as_slice())
    }

    /// Replaces the sender-side replica (resync, restart); ignored by stateless schemes.
    pub fn set_replica(&mut self, replica: &[f64]) {
        if self.kind == SchemeKind::SingleBitSign {
            self.replica.clear();
            self.replica.extend_from_slice(replica);
        }
    }
}

/// The receiving side: a neighbour's replica `a_k` of `phi_k`.
#[derive(Debug, Clone, PartialEq)]
pub struct Decoder {
    kind: SchemeKind,
    sigma: f64,
    a: Vec<f64>,
    scratch: Vec<f64>,
}

impl Decoder {
    /// A replica of a node whose reconstruction step size is `sigma`, in its initial state.
    pub fn new(kind: SchemeKind, m: usize, sigma: f64) -> Self {
        Self {
            kind,
            sigma,
            a: kind.initial_replica(m),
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

    /// Replaces the replica (resync from the sender's state).
    pub fn set_estimate(&mut self, a: &[f64]) {
        self.a.clear();
        self.a.extend_from_slice(a);
    }

    /// Applies one update. On error the replica is unchanged.
    pub fn apply(&mut self, payload: &Payload, projection: &Projection) -> Result<(), DecodeError> {
        let m = self.a.len();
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

/// ATC combination at node `i`:
/// `w_i = lambda_ii phi_i + s_i sum_{k != i} lambda_ik a_k`, with `s_i = ||phi_i||` for
/// `single-bit-projection` (its replicas are unit vectors) and `1` otherwise;
/// `no-cooperation` gives `w_i = phi_i`. `neighbours` yields `(lambda_ik, a_k)`.
#[inline(always)]
pub fn combine<'a>(
    kind: SchemeKind,
    self_weight: f64,
    phi: &[f64],
    neighbours: impl IntoIterator<Item = (f64, &'a [f64])>,
    w: &mut [f64],
) {
    kernel::combine::<0, f64>(kind, self_weight, phi, neighbours, w);
}

/// LMS adaptation `phi = w + mu u (d - u^T w)`; returns the a-priori error `e = d - u^T w`.
#[inline(always)]
pub fn adapt(w: &[f64], u: &[f64], d: f64, mu: f64, phi: &mut [f64]) -> f64 {
    kernel::adapt::<0, f64>(w, u, d, mu, phi)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::projection::ProjectionSource;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn projection(t: u64, rows: usize, m: usize, std: f64, gain: bool) -> Projection {
        let mut g = Vec::new();
        ProjectionSource::new(17).fill_standard(t, rows, m, &mut g);
        Projection::from_standard(&g, rows, m, std, gain)
    }

    #[test]
    fn names_and_bits() {
        assert_eq!(
            SchemeKind::ReducedDim { r: 3 }.to_string(),
            "reduced-dim-r3"
        );
        assert_eq!(SchemeKind::Full.payload_bits(6), 384);
        assert_eq!(SchemeKind::SingleBitSign.payload_bits(6), 1);
        assert_eq!(
            SchemeKind::parse("reduced-dim", Some(2)).unwrap(),
            SchemeKind::ReducedDim { r: 2 }
        );
        assert!(SchemeKind::parse("quantum", None).is_err());
    }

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

    #[test]
    fn combine_rules() {
        let phi = [3.0, 4.0];
        let a = [1.0, 0.0];
        let mut w = [0.0; 2];
        combine(SchemeKind::Full, 0.5, &phi, [(0.5, &a[..])], &mut w);
        assert_eq!(w, [2.0, 2.0]);
        combine(
            SchemeKind::SingleBitProjection,
            0.5,
            &phi,
            [(0.5, &a[..])],
            &mut w,
        );
        assert_eq!(w, [1.5 + 2.5, 2.0]);
        combine(
            SchemeKind::NoCooperation,
            0.5,
            &phi,
            [(0.5, &a[..])],
            &mut w,
        );
        assert_eq!(w, phi);
    }

    fn vector(m: usize) -> impl Strategy<Value = Vec<f64>> {
        prop::collection::vec(-10.0f64..10.0, m)
    }

    proptest! {
        /// The sender's replica of single-bit-sign equals every receiver's, whatever it sends.
        #[test]
        fn sign_sender_and_receivers_agree(
            phis in prop::collection::vec(vector(5), 1..40),
            sigma in 0.001f64..1.0,
            t0 in 1u64..10_000,
        ) {
            let kind = SchemeKind::SingleBitSign;
            let mut enc = Encoder::new(kind, 5, sigma);
            let mut receivers = vec![Decoder::new(kind, 5, sigma); 3];
            let mut msg = Payload::Nothing;
            for (i, phi) in phis.iter().enumerate() {
                let p = projection(t0 + i as u64, 1, 5, 0.1, false);
                enc.encode(phi, &p, &mut msg);
                for r in &mut receivers {
                    r.apply(&msg, &p).unwrap();
                }
            }
            for r in &receivers {
                prop_assert_eq!(r.estimate(), enc.replica().unwrap());
            }
        }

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

        /// Full reconstruction is lossless.
        #[test]
        fn full_round_trips(phi in vector(7)) {
            let p = Projection::none();
            let mut enc = Encoder::new(SchemeKind::Full, 7, 1.0);
            let mut dec = Decoder::new(SchemeKind::Full, 7, 1.0);
            let mut msg = Payload::Nothing;
            enc.encode(&phi, &p, &mut msg);
            dec.apply(&msg, &p).unwrap();
            prop_assert_eq!(dec.estimate(), &phi[..]);
            prop_assert_eq!(msg.bits(), 7 * 64);
        }
    }
}
