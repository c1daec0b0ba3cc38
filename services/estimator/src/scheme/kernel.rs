//! The per-scheme arithmetic on plain slices. [`Encoder`](super::Encoder),
//! [`Decoder`](super::Decoder) and the simulator's
//! [`SchemeNetwork`](crate::network::SchemeNetwork) all call these, so every path computes the
//! same numbers.
//!
//! Every function is generic over the number type `R` ([`Real`]: `f64` for one trial, or
//! [`Lanes`](crate::lanes::Lanes) for several trials in lockstep) and takes the dimension as a
//! const parameter `M`: `0` means "the length of the slices"; the simulator instantiates the
//! common small dimensions, for which the vector loops unroll completely. The operations and
//! their order are the same for every `R` and `M`, so all instantiations agree bit for bit.
//!
//! (A file of its own: this is the arithmetic itself, one copy of every operation for the
//! encoder, the decoder, the projections, the node and the simulator's network alike.)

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
pub fn project<const M: usize, R: Real>(projection: &ProjectionView<R>, x: &[R], out: &mut [R]) {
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
    combine_weighted::<M, R>(
        kind,
        R::splat(self_weight),
        phi,
        neighbours.into_iter().map(|(l, a)| (R::splat(l), a)),
        w,
    );
}

/// [`combine`] with weights that may differ between lanes (the resilient combination,
/// where each trial leaves out its own worst neighbours: weight 0).
#[inline(always)]
pub fn combine_weighted<'a, const M: usize, R: Real>(
    kind: super::SchemeKind,
    self_weight: R,
    phi: &[R],
    neighbours: impl IntoIterator<Item = (R, &'a [R])>,
    w: &mut [R],
) {
    let (phi, w) = (fixed::<M, R>(phi), fixed_mut::<M, R>(w));
    if kind == super::SchemeKind::NoCooperation {
        w.copy_from_slice(phi);
        return;
    }
    let scale = combine_scale::<M, R>(kind, phi);
    w.iter_mut()
        .zip(phi)
        .for_each(|(wj, pj)| *wj = self_weight * *pj);
    for (lambda, a) in neighbours {
        axpy::<M, R>(scale * lambda, a, w);
    }
}

/// What a neighbour's replica is multiplied by in the combination: `||phi||` for
/// `single-bit-projection` (its replicas are unit directions), 1 otherwise.
#[inline(always)]
pub fn combine_scale<const M: usize, R: Real>(kind: super::SchemeKind, phi: &[R]) -> R {
    if kind == super::SchemeKind::SingleBitProjection {
        let phi = fixed::<M, R>(phi);
        dot::<M, R>(phi, phi).sqrt()
    } else {
        R::splat(1.0)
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
