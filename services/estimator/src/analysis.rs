//! Mean stability (paper §IV) and theoretical steady-state MSD.
//!
//! **Mean stability.** The paper's eq. (dev) stacks the deviations `Delta phi` and `Delta a`:
//!
//! ```text
//! [ (I - D R) G    (I - D R) G~ ]
//! [      0         I - S H̄     ]
//! ```
//!
//! The matrix is block upper-triangular, so its spectral radius is the larger of
//! `rho((I - D R) G)` (the adaptation block) and `rho(I - S H̄)` (the reconstruction block).
//! With isotropic regressors `R_u,k = r_k I`, `(I - D R) G = (diag(1 - mu_k r_k) Lambda) ⊗ I_m`,
//! so the first is the spectral radius of an `N x N` matrix. The reconstruction block is
//! block-diagonal per sender:
//! * `reduced-dim` (r): `H̄ = E[P_C] = (r/m) I` for i.i.d. Gaussian `C`, eigenvalues
//!   `1 - sigma_k r/m`. The per-realization update `I - sigma P_C` has eigenvalues `1` and
//!   `1 - sigma`, which is the paper's condition `|1 - sigma_k| < 1`; both are reported and both
//!   must hold (for `sigma` in `(2, 2m/r)` the mean converges but the error energy grows).
//! * `single-bit-sign`: by Price's theorem, `E[c sign(c^T x)] = sqrt(2/pi) s x / ||x||` for
//!   `c ~ N(0, s^2 I)`, so the mean update is linear only around an operating point. We use
//!   `||Delta a|| = sqrt(E||w_o||^2)` (the initial reconstruction error), giving eigenvalues
//!   `1 - sigma_k s sqrt(2/pi) / sqrt(E||w_o||^2)`. (The paper writes `E[eps^2]` where Price's
//!   theorem gives `sqrt(E[eps^2])`; we use the latter.) The linearization holds until the
//!   error reaches the chattering floor of a sign algorithm, about `sigma s sqrt(2/pi) / 2`.
//! * `single-bit-projection` is outside the paper's linear analysis; its replicas are unit
//!   vectors, bounded by construction, so only the adaptation block is reported.
//!
//! **Steady-state MSD** of `full` and `no-cooperation` (`G = I`): with `w~ = w_o - w`,
//! `w~(t) = A (I - M U U^T) w~(t-1) - A M U v`, `A = Lambda ⊗ I`. Under the independence
//! assumption `P = E[w~ w~^T]` obeys `P = B P B^T + Y + A M Q(P) M A^T` with
//! `B = A (I - M R)`, `Y = A M S M A^T` (docs/algorithms.md, "Stability and steady-state theory"), and the fourth-moment term
//! `Q(P) = diag_k(E[u u^T P_kk u u^T] - R P_kk R) = diag_k(r_k^2 (m + 1) p_kk I)` for real
//! Gaussian regressors. The fixed point has the form `P = P_N ⊗ I_m`, so the `N x N`
//! recursion is solved, directly and in bounded work ([`crate::mean_square`]: a Stein
//! equation by doubling and one linear solve); network MSD = `m tr(P_N) / N`. Both the Gaussian result (what a simulation
//! should match) and the second-order form of docs/algorithms.md without `Q` are reported; at the paper's
//! `mu = 0.3` the second-order form is about 0.2 dB optimistic. Noise variances are averaged
//! over the `beta` draw, which is exact because `P` is linear in them.

use nalgebra::DMatrix;
use serde::Serialize;

use crate::data::DataSpec;
use crate::mean_square::{Budget, Recursion};
use crate::network::SchemeSpec;
use crate::scheme::SchemeKind;
use crate::sim::db;
use crate::weights::CombinationWeights;

/// Stability and theory of one scheme.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SchemeAnalysis {
    /// `reduced-dim`, `full`, ...
    pub scheme: &'static str,
    /// Spectral radius of the paper's block matrix (eq. dev).
    pub spectral_radius: f64,
    /// `rho((I - D R) G)`.
    pub adaptation_spectral_radius: f64,
    /// `rho(I - S H̄)`, where the paper's analysis covers the scheme.
    pub reconstruction_spectral_radius: Option<f64>,
    /// `max_k |1 - sigma_k|` (reduced-dim): the paper's per-step condition.
    pub reconstruction_step_factor: Option<f64>,
    /// Whether the scheme is stable in the mean (all reported radii below 1).
    pub mean_stable: bool,
    /// Theoretical steady-state network MSD in dB (Gaussian regressors), full/no-cooperation.
    pub theory_steady_state_msd_db: Option<f64>,
    /// The same from the second-order recursion `P = B P B^T + Y` of docs/algorithms.md.
    pub theory_steady_state_msd_db_second_order: Option<f64>,
    /// What the numbers mean where it is not obvious.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub note: Option<&'static str>,
}

/// Analyzes one scheme on a network: [`analyze_mean`], then the theory within
/// [`THEORY_FLOPS`].
pub fn analyze_scheme(
    weights: &CombinationWeights,
    data: &DataSpec,
    spec: &SchemeSpec,
) -> SchemeAnalysis {
    let mut budget = Budget::new(THEORY_FLOPS);
    with_theory(
        analyze_mean(weights, data, spec),
        weights,
        data,
        spec,
        &mut budget,
    )
}

/// The theoretical steady-state MSD added to `analysis` (both forms) where the theory covers
/// the scheme and the network (`full` and `no-cooperation`, a constant `w_o`, at most
/// [`THEORY_MAX_NODES`] nodes) and `budget` allows; otherwise unchanged.
pub fn with_theory(
    mut analysis: SchemeAnalysis,
    weights: &CombinationWeights,
    data: &DataSpec,
    spec: &SchemeSpec,
    budget: &mut Budget,
) -> SchemeAnalysis {
    let kind = spec.kind;
    let n = weights.len();
    // the theory is for a constant w_o: a random walk adds a tracking term it leaves out
    if !(matches!(kind, SchemeKind::Full | SchemeKind::NoCooperation)
        && n <= THEORY_MAX_NODES
        && data.drift == 0.0)
    {
        return analysis;
    }
    let lambda = if kind == SchemeKind::NoCooperation {
        DMatrix::identity(n, n)
    } else {
        weights.matrix().clone()
    };
    // both forms from one Stein operator: B does not depend on the fourth-moment term
    if let Ok(steady) = Recursion::new(&lambda, data, &spec.mu, true).steady_states(budget) {
        analysis.theory_steady_state_msd_db = steady.gaussian.map(db);
        analysis.theory_steady_state_msd_db_second_order = steady.second_order.map(db);
    }
    analysis
}

/// Stability in the mean of one scheme on a network (no theory: see [`with_theory`]); what
/// every configuration check runs.
pub fn analyze_mean(
    weights: &CombinationWeights,
    data: &DataSpec,
    spec: &SchemeSpec,
) -> SchemeAnalysis {
    let n = weights.len();
    let m = data.dimension as f64;
    let r_u = data.regressor_variance;
    let kind = spec.kind;
    let lambda = if kind == SchemeKind::NoCooperation {
        DMatrix::identity(n, n)
    } else {
        weights.matrix().clone()
    };
    let contraction: Vec<f64> = spec.mu.iter().map(|mu| 1.0 - mu * r_u).collect();
    let adaptation = adaptation_radius(&lambda, &contraction);
    let max_abs = |v: Vec<f64>| v.into_iter().map(f64::abs).fold(0.0, f64::max);
    let (reconstruction, step_factor, note) = match kind {
        SchemeKind::NoCooperation | SchemeKind::Full => (None, None, None),
        SchemeKind::ReducedDim { r } => (
            Some(max_abs(
                spec.sigma.iter().map(|s| 1.0 - s * r as f64 / m).collect(),
            )),
            Some(max_abs(spec.sigma.iter().map(|s| 1.0 - s).collect())),
            None,
        ),
        SchemeKind::SingleBitSign => {
            let operating = data.mean_target_energy().sqrt().max(f64::MIN_POSITIVE);
            let gain = spec.projection_std * (2.0 / std::f64::consts::PI).sqrt() / operating;
            (
                Some(max_abs(spec.sigma.iter().map(|s| 1.0 - s * gain).collect())),
                None,
                Some(
                    "reconstruction block linearized (Price's theorem) at ||Delta a|| = sqrt(E||w_o||^2)",
                ),
            )
        }
        SchemeKind::SingleBitProjection => (
            None,
            None,
            Some(
                "reconstruction outside the paper's linear analysis (unit-norm replicas, bounded)",
            ),
        ),
        SchemeKind::PartialDiffusion { .. } => (
            None,
            None,
            Some("reconstruction exact on every coordinate once per ceil(m / coords) iterations"),
        ),
        SchemeKind::AdaptiveSingleBit
        | SchemeKind::QuantizedDifferential { .. }
        | SchemeKind::BatchedSingleBit { .. } => (
            None,
            None,
            Some(
                "reconstruction adapts its own step (bounded), outside the linear analysis: adaptation part only",
            ),
        ),
    };
    let spectral = [Some(adaptation), reconstruction, step_factor]
        .into_iter()
        .flatten()
        .fold(0.0, f64::max);
    SchemeAnalysis {
        scheme: kind.name(),
        spectral_radius: spectral,
        adaptation_spectral_radius: adaptation,
        reconstruction_spectral_radius: reconstruction,
        reconstruction_step_factor: step_factor,
        mean_stable: spectral < 1.0,
        theory_steady_state_msd_db: None,
        theory_steady_state_msd_db_second_order: None,
        note,
    }
}

/// Largest network for which the theoretical MSD is computed (a Stein solve costs `4 K N^3`
/// operations, `K` the number of doublings, and the steady state takes up to `N` of them);
/// larger networks report none.
pub const THEORY_MAX_NODES: usize = 100;

/// Work bound of the theory of one scheme, in floating-point operations (about 1 s here; see
/// [`crate::stability::CHECK_FLOPS`]).
pub const THEORY_FLOPS: f64 = 2e10;

/// Largest network whose adaptation block is decomposed exactly (Schur); beyond, see
/// [`adaptation_radius`].
const EXACT_EIGEN_MAX_NODES: usize = 300;

/// `rho(diag(c) Lambda)` for a row-stochastic, non-negative `Lambda`.
///
/// Equal `c_i` give `|c|` exactly (`rho(Lambda) = 1`). Otherwise small networks are
/// decomposed exactly; large ones use power iteration on `diag(|c|) Lambda`, whose Perron root
/// bounds the spectral radius from above (and equals it when every `c_i >= 0`).
pub fn adaptation_radius(lambda: &DMatrix<f64>, c: &[f64]) -> f64 {
    let n = lambda.nrows();
    if n == 0 {
        return 0.0;
    }
    if c.iter().all(|&x| x == c[0]) {
        return c[0].abs();
    }
    if n <= EXACT_EIGEN_MAX_NODES {
        return spectral_radius(&DMatrix::from_fn(n, n, |i, k| c[i] * lambda[(i, k)]));
    }
    let a = DMatrix::from_fn(n, n, |i, k| c[i].abs() * lambda[(i, k)]);
    let mut x = nalgebra::DVector::from_element(n, 1.0);
    let mut estimate = 0.0;
    for _ in 0..10_000 {
        let y = &a * &x;
        let norm = y.amax();
        if norm == 0.0 {
            return 0.0;
        }
        let done = (norm - estimate).abs() <= 1e-12 * norm;
        estimate = norm;
        x = y / norm;
        if done {
            break;
        }
    }
    estimate
}

/// Spectral radius of a square matrix (Schur decomposition).
pub fn spectral_radius(a: &DMatrix<f64>) -> f64 {
    if a.is_empty() {
        return 0.0;
    }
    a.complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max)
}

/// Steady-state network MSD (linear) of ATC LMS with combination matrix `lambda`, or `None`
/// if the recursion has no fixed point (mean-square unstable) or needs more than
/// [`THEORY_FLOPS`]. `fourth_moment` adds the Gaussian fourth-order term. Solved directly
/// ([`crate::mean_square`]).
pub fn steady_state_msd(
    lambda: &DMatrix<f64>,
    data: &DataSpec,
    mu: &[f64],
    fourth_moment: bool,
) -> Option<f64> {
    Recursion::new(lambda, data, mu, fourth_moment)
        .steady_state_msd(&mut Budget::new(THEORY_FLOPS))
        .ok()
        .flatten()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;
    use approx::assert_relative_eq;

    #[test]
    fn no_cooperation_matches_the_closed_form() {
        let s = Scenario::paper_fig3();
        let a = analyze_scheme(&s.weights, &s.data, &s.schemes[0]);
        // single LMS, Gaussian regressors: MSD = m mu sv^2 / (2 - mu r (m + 2))
        let (m, mu, r, sv) = (6.0, 0.03, 0.1, 0.05);
        let closed = m * mu * sv / (2.0 - mu * r * (m + 2.0));
        assert_relative_eq!(
            a.theory_steady_state_msd_db.unwrap(),
            db(closed),
            epsilon = 1e-9
        );
        let second = m * mu * sv / (2.0 - mu * r);
        assert_relative_eq!(
            a.theory_steady_state_msd_db_second_order.unwrap(),
            db(second),
            epsilon = 1e-9
        );
        assert_relative_eq!(a.spectral_radius, 1.0 - mu * r, epsilon = 1e-12);
        assert!(a.mean_stable);
    }

    #[test]
    fn reduced_dim_reports_both_conditions() {
        let mut s = Scenario::paper_fig3();
        let spec = &mut s.schemes[2];
        let a = analyze_scheme(&s.weights, &s.data, spec);
        assert_relative_eq!(
            a.reconstruction_spectral_radius.unwrap(),
            1.0 - 0.5 / 6.0,
            epsilon = 1e-12
        );
        assert_relative_eq!(a.reconstruction_step_factor.unwrap(), 0.5, epsilon = 1e-12);
        assert!(a.mean_stable);
        spec.sigma = vec![2.5; 7];
        let a = analyze_scheme(&s.weights, &s.data, spec);
        assert!(!a.mean_stable && a.spectral_radius >= 1.5 - 1e-12);
    }

    #[test]
    fn large_step_is_unstable() {
        let mut s = Scenario::paper_fig3();
        s.schemes[1].mu = vec![25.0; 7];
        let a = analyze_scheme(&s.weights, &s.data, &s.schemes[1]);
        assert!(!a.mean_stable);
        assert!(a.theory_steady_state_msd_db.is_none());
    }

    #[test]
    fn adaptation_radius_paths_agree() {
        let t = crate::topology::Topology::random_geometric(40, 0.3, 2).unwrap();
        let w = CombinationWeights::new(&crate::weights::CombinationRule::Metropolis, &t).unwrap();
        let c: Vec<f64> = (0..40).map(|i| 0.9 + 0.002 * i as f64).collect();
        let exact = spectral_radius(&DMatrix::from_fn(40, 40, |i, k| c[i] * w.matrix()[(i, k)]));
        assert_relative_eq!(adaptation_radius(w.matrix(), &c), exact, epsilon = 1e-12);
        assert_relative_eq!(adaptation_radius(w.matrix(), &[0.97; 40]), 0.97);
        // the power-iteration path on a large network equals the exact value for c >= 0
        let big = crate::topology::Topology::random_geometric(400, 0.12, 2).unwrap();
        let wb =
            CombinationWeights::new(&crate::weights::CombinationRule::Metropolis, &big).unwrap();
        let cb: Vec<f64> = (0..400).map(|i| 0.9 + 0.0002 * i as f64).collect();
        let exact = spectral_radius(&DMatrix::from_fn(400, 400, |i, k| {
            cb[i] * wb.matrix()[(i, k)]
        }));
        assert_relative_eq!(adaptation_radius(wb.matrix(), &cb), exact, epsilon = 1e-9);
    }

    #[test]
    fn full_diffusion_beats_its_nodes_alone() {
        let s = Scenario::paper_fig3();
        let full = analyze_scheme(&s.weights, &s.data, &s.schemes[1]);
        let alone = steady_state_msd(&DMatrix::identity(7, 7), &s.data, &[0.3; 7], true).unwrap();
        assert!(full.theory_steady_state_msd_db.unwrap() < db(alone));
        assert!(full.adaptation_spectral_radius < 1.0);
    }
}
