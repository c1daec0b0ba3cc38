//! The kernels of the schemes beyond the paper (issue 7: the bits/quality frontier).
//!
//! The paper's single-bit schemes reconstruct with a *fixed* step `sigma`: small enough for a
//! low steady-state error, it takes thousands of iterations to catch up with an estimate that
//! moved far; large enough to catch up, the replica rattles around `phi_k`. The schemes here
//! adapt instead, from what both ends already share, so they cost no extra bits:
//!
//! | scheme | payload per iteration | state at both ends (`a` and ...) |
//! |---|---|---|
//! | `adaptive-single-bit` | `sign(phi_k[j] - a[j])`, `j = t mod m` | a step and the last bit per coordinate |
//! | `quantized-differential` (b) | `m` levels of `b` bits: dithered uniform quantization of `phi_k - a` | a step per coordinate |
//! | `partial-diffusion` (c) | `c` coordinates of `phi_k`, rotating | nothing |
//! | `batched-single-bit` (B) | the `B` bits of `adaptive-single-bit` of iterations `t-B+1..=t`, every `B`-th iteration | as `adaptive-single-bit`, at the last batch |
//!
//! **Adaptive single bit** is adaptive delta modulation (Jayant) run on one coordinate per
//! iteration, in rotation: coordinate `j`'s step grows by [`GROWTH`] when its bit repeats the
//! previous bit of `j` (the replica is still behind: go faster) and shrinks by [`SHRINK`] when
//! it flips (it overshot: go finer), then `a[j] += step[j] * bit`. Both ends run exactly this
//! on the bits, so the sender's replica equals every receiver's.
//!
//! **Quantized differential** sends the difference `x = phi_k - a` (the replica is the error
//! feedback: what was lost by quantizing is still in the next difference, as in CHOCO-gossip)
//! through a `2^b`-level midrise quantizer of step `step[j]` with subtractive dither
//! `d = dither(t, j)` (uniform in `[-1/2, 1/2)`, the same at both ends): level
//! `l = clamp(floor(x / step + d + 2^(b-1)), 0, 2^b - 1)`, reconstruction
//! `a[j] += (l - (2^b - 1) / 2 - d) step[j]`. The step adapts like Jayant's quantizer: it grows by
//! [`GROWTH`] when the level is an outer one (the quantizer saturated), shrinks by `1/GROWTH`
//! when the level is in the central half (the step is coarser than the difference), and is
//! kept otherwise.
//!
//! **Partial diffusion** (Arablouei et al.) sends `c` of the `m` coordinates, those with
//! indices `(t c + l) mod m` for `l < c`; the replica keeps the last value received of the others.
//!
//! Steps stay within [`MIN_STEP`]`..=`[`MAX_STEP`]. All kernels are generic over [`Real`] like
//! [`crate::scheme::kernel`], with the same operations in every lane.

use crate::lanes::Real;

/// Step growth factor of the adaptive schemes.
pub const GROWTH: f64 = 1.5;
/// Step factor of delta modulation on a flip. `GROWTH * SHRINK < 1`, so on a constant input the
/// `+ + - -` idle pattern shrinks instead of cycling (Jayant's symmetric `1/GROWTH` would cycle).
pub const SHRINK: f64 = 0.5;
/// Bounds of an adaptive step.
pub const MIN_STEP: f64 = 1e-12;
/// The upper bound is what a step of one bit may move a coordinate: a `sigma` far above the
/// scale of the estimates (the control API accepts any positive one) would otherwise throw the
/// replicas out by that much before the step has shrunk back.
pub const MAX_STEP: f64 = 1e3;
/// Bits per level of `quantized-differential`.
pub const MIN_QUANT_BITS: usize = 2;
pub const MAX_QUANT_BITS: usize = 16;
/// Largest batch of `batched-single-bit`.
pub const MAX_BATCH: usize = 1024;

/// The coordinate `adaptive-single-bit` codes at iteration `t`.
#[inline(always)]
pub fn coordinate(t: u64, m: usize) -> usize {
    (t % m as u64) as usize
}

/// The `l`-th coordinate `partial-diffusion` with `c` coordinates sends at iteration `t`.
#[inline(always)]
pub fn partial_coordinate(t: u64, c: usize, l: usize, m: usize) -> usize {
    ((t % m as u64) as usize * c + l) % m
}

/// The subtractive dither of coordinate `j` at iteration `t`, uniform in `[-1/2, 1/2)`:
/// `splitmix64(t * 2^32 + j)`, top 53 bits, minus 1/2 (the same at every node and in every
/// trial; it only has to be shared).
#[inline(always)]
pub fn dither(t: u64, j: usize) -> f64 {
    let mut z = t
        .wrapping_shl(32)
        .wrapping_add(j as u64)
        .wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 * (1.0 / (1u64 << 53) as f64) - 0.5
}

#[inline(always)]
fn clamp_step<R: Real>(s: R) -> R {
    let s = R::select(s.gt(R::splat(MAX_STEP)), R::splat(MAX_STEP), s);
    R::select(R::splat(MIN_STEP).gt(s), R::splat(MIN_STEP), s)
}

/// One adaptive-delta-modulation step on coordinate `j` with `bit` (`true`: `+1`): adapts
/// `step[j]` from the previous bit `last[j]` (`0`: none yet, the step is kept), moves `a[j]`
/// and remembers the bit.
#[inline(always)]
pub fn adm_apply<R: Real>(j: usize, bit: R::Mask, a: &mut [R], step: &mut [R], last: &mut [R]) {
    let b = R::select(bit, R::splat(1.0), R::splat(-1.0));
    let agreement = b * last[j];
    let s = step[j];
    let s = R::select(
        agreement.gt(R::splat(0.0)),
        s * R::splat(GROWTH),
        R::select(R::splat(0.0).gt(agreement), s * R::splat(SHRINK), s),
    );
    let s = clamp_step(s);
    step[j] = s;
    a[j] = a[j] + s * b;
    last[j] = b;
}

/// `adaptive-single-bit` sender at iteration `t`: the bit `phi[j] >= a[j]` of this
/// iteration's coordinate, applied to the sender's own state (the same as every receiver's).
#[inline(always)]
pub fn adm_encode<R: Real>(
    t: u64,
    phi: &[R],
    a: &mut [R],
    step: &mut [R],
    last: &mut [R],
) -> R::Mask {
    let j = coordinate(t, a.len());
    let bit = (phi[j] - a[j]).non_negative();
    adm_apply::<R>(j, bit, a, step, last);
    bit
}

/// `quantized-differential` sender at iteration `t` with `bits` per level: writes the level of
/// every coordinate into `levels` (as numbers `0..2^bits`) and applies them to the sender's
/// own state.
#[inline(always)]
pub fn quant_encode<R: Real>(
    t: u64,
    bits: usize,
    phi: &[R],
    a: &mut [R],
    step: &mut [R],
    levels: &mut [R],
) {
    let top = R::splat(((1u64 << bits) - 1) as f64);
    let half = R::splat((1u64 << (bits - 1)) as f64);
    for (j, l) in levels.iter_mut().enumerate() {
        let x = phi[j] - a[j];
        let raw = (x / step[j] + R::splat(dither(t, j)) + half).floor();
        let raw = R::select(raw.gt(top), top, raw);
        // NaN (a non-finite phi) also lands on level 0: the receiver only ever sees levels
        *l = R::select(raw.gt(R::splat(0.0)), raw, R::splat(0.0));
    }
    quant_apply::<R>(t, bits, levels, a, step);
}

/// `quantized-differential` receiver: `a[j] += (l_j - (2^b - 1)/2 - d) step[j]`, then each
/// step adapts to where its level was (outer: grow; central half: shrink; else keep).
#[inline(always)]
pub fn quant_apply<R: Real>(t: u64, bits: usize, levels: &[R], a: &mut [R], step: &mut [R]) {
    let top = ((1u64 << bits) - 1) as f64;
    let centre = R::splat(top / 2.0);
    let inner = R::splat(top / 4.0);
    for (j, &l) in levels.iter().enumerate() {
        let s = step[j];
        let offset = l - centre;
        a[j] = a[j] + (offset - R::splat(dither(t, j))) * s;
        let outer = R::mask_or(R::splat(0.5).gt(l), l.gt(R::splat(top - 0.5)));
        let distance = R::select(offset.gt(R::splat(0.0)), offset, R::splat(0.0) - offset);
        let factor = R::select(
            outer,
            R::splat(GROWTH),
            R::select(inner.gt(distance), R::splat(1.0 / GROWTH), R::splat(1.0)),
        );
        step[j] = clamp_step(s * factor);
    }
}

/// `partial-diffusion` sender: the `c = values.len()` coordinates of iteration `t`.
#[inline(always)]
pub fn partial_encode<R: Real>(t: u64, phi: &[R], values: &mut [R]) {
    let (m, c) = (phi.len(), values.len());
    for (l, v) in values.iter_mut().enumerate() {
        *v = phi[partial_coordinate(t, c, l, m)];
    }
}

/// `partial-diffusion` receiver: the coordinates of iteration `t` take the values sent.
#[inline(always)]
pub fn partial_apply<R: Real>(t: u64, values: &[R], a: &mut [R]) {
    let (m, c) = (a.len(), values.len());
    for (l, &v) in values.iter().enumerate() {
        a[partial_coordinate(t, c, l, m)] = v;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dither_is_uniform_and_shared() {
        let n = 100_000;
        let xs: Vec<f64> = (0..n).map(|i| dither(i / 7, (i % 7) as usize)).collect();
        assert!(xs.iter().all(|x| (-0.5..0.5).contains(x)));
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.005, "mean {mean}");
        assert!((var - 1.0 / 12.0).abs() < 0.002, "variance {var}");
        assert_eq!(dither(12, 3), dither(12, 3));
        assert_ne!(dither(12, 3), dither(13, 3));
    }

    #[test]
    fn adm_grows_on_repeats_and_shrinks_on_flips() {
        let (mut a, mut step, mut last) = (vec![0.0], vec![0.1], vec![0.0]);
        adm_apply::<f64>(0, true, &mut a, &mut step, &mut last);
        assert_eq!((a[0], step[0]), (0.1, 0.1), "the first bit keeps the step");
        adm_apply::<f64>(0, true, &mut a, &mut step, &mut last);
        assert!((step[0] - 0.15).abs() < 1e-15);
        adm_apply::<f64>(0, false, &mut a, &mut step, &mut last);
        assert!((step[0] - 0.075).abs() < 1e-15);
        assert!((a[0] - 0.175).abs() < 1e-15);
    }

    #[test]
    fn adm_catches_a_far_target_geometrically() {
        let m = 3;
        let phi = [40.0, -7.0, 0.001];
        let (mut a, mut step, mut last) = (vec![0.0; m], vec![0.01; m], vec![0.0; m]);
        for t in 1..=300 {
            adm_encode::<f64>(t, &phi, &mut a, &mut step, &mut last);
        }
        for (x, y) in a.iter().zip(&phi) {
            assert!((x - y).abs() < 1e-3 * (1.0 + y.abs()), "{a:?} vs {phi:?}");
        }
    }

    #[test]
    fn quantizer_tracks_with_bounded_error() {
        for bits in [2, 3, 8] {
            let m = 4;
            let (mut a, mut step, mut levels) = (vec![0.0; m], vec![0.01; m], vec![0.0; m]);
            let phi = [3.0, -2.0, 0.5, 10.0];
            for t in 1..=200 {
                quant_encode::<f64>(t, bits, &phi, &mut a, &mut step, &mut levels);
                assert!(
                    levels
                        .iter()
                        .all(|&l| l >= 0.0 && l < (1u64 << bits) as f64)
                );
            }
            for (x, y) in a.iter().zip(&phi) {
                assert!((x - y).abs() < 1e-6, "bits {bits}: {a:?}");
            }
        }
    }

    #[test]
    fn partial_diffusion_covers_every_coordinate() {
        let m = 5;
        for c in 1..=m {
            let mut seen = vec![false; m];
            for t in 0..m as u64 {
                for l in 0..c {
                    seen[partial_coordinate(t, c, l, m)] = true;
                }
            }
            assert!(seen.iter().all(|&s| s), "c = {c}");
        }
    }
}
