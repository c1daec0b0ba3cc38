//! LMS adaptation ([`adapt`]) and ATC combination ([`combine`]) for one trial (`f64`), with the
//! two vector reductions the rest of the crate uses ([`dot`], [`squared_distance`]).
//!
//! Separate from [`kernel`](super::kernel), whose generic versions these call with `f64` and
//! the dimension taken from the slices: these are the plain entry points for the node, the
//! tests and the other modules.

use super::SchemeKind;
use super::kernel;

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
}
