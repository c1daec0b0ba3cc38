//! Whether a configuration may run: the one stability check every path uses.
//!
//! A configuration reaches a node by the control API (a REST change), by the control
//! service's zenoh publication, or by a node's own network file. All of them pass through
//! [`check`], so a setting the REST path would refuse is refused on the wire too (a
//! `NetworkConfig` published by anyone else on the LAN with `mu = 5` never runs).
//!
//! Two conditions, in order:
//! 1. **Mean stability** by the analysis `diffusion analyze` runs ([`analyze_mean`]): a
//!    mean-unstable network diverges, so it is refused with the spectral radius in the message.
//! 2. **Mean-square stability.** Mean stability is not enough: `mu` between the mean-square
//!    and the mean bounds keeps the mean estimate stable while its MSD grows without bound (a
//!    fuzzing run found `mu = 5` on one node of the paper network: +1200 dB within 3000
//!    iterations). A configuration where every node meets the per-node sufficient condition
//!    `mu_k < 2 / ((m + 2) r_u)` (each node's own LMS mean-square stable) is accepted at once;
//!    otherwise [`crate::mean_square::Recursion::decide`] answers, by direct methods (a diagonal
//!    bound, `O(E)` per power step, then the exact condition through a Stein equation solved by doubling),
//!    within a work bound ([`CHECK_FLOPS`], counted in operations so that the control service
//!    and every node that re-checks the configuration reach the same answer). A configuration
//!    that cannot be decided within it, or that sits at the edge, is refused and says so.
//!
//! The compressed schemes are all checked alike: the estimator's mean-stability analysis as it
//! stands for the scheme (for `adaptive-single-bit`, `quantized-differential`,
//! `batched-single-bit` and `partial-diffusion` it covers the adaptation block only; its `note`
//! says why), then the same mean-square check with the combination weights.

use nalgebra::DMatrix;
use thiserror::Error;

use crate::analysis::{SchemeAnalysis, analyze_mean};
use crate::data::DataSpec;
use crate::mean_square::{Budget, Recursion, Stop, Verdict};
use crate::network::SchemeSpec;
use crate::scheme::SchemeKind;
use crate::weights::CombinationWeights;

/// Why a configuration would not be stable.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum StabilityError {
    #[error(
        "refused: {scheme} would be unstable in the mean: spectral radius {spectral_radius} >= 1 ({detail}); lower mu (or sigma)"
    )]
    Unstable {
        scheme: String,
        spectral_radius: f64,
        detail: String,
    },
    #[error(
        "refused: {scheme} would be unstable in the mean square: {detail}; each node's own LMS is mean-square stable for mu < {bound:.4} = 2 / ((m + 2) r_u){nodes}"
    )]
    MeanSquareUnstable {
        scheme: String,
        detail: String,
        /// `2 / ((m + 2) r_u)`.
        bound: f64,
        /// The nodes above that bound, as text.
        nodes: String,
    },
    #[error(
        "refused: whether {scheme} is stable in the mean square could not be decided: {reason}; lower mu below {bound:.4} = 2 / ((m + 2) r_u) on node(s) {nodes}, where it is decided at once"
    )]
    Undecided {
        scheme: String,
        reason: Stop,
        bound: f64,
        nodes: String,
    },
}

/// Work bound of [`check`], in floating-point operations: about 1 s on one core of the 2-core
/// machine here (`controlbench`'s 1000-node refusal spends it in 1.05 s); the exact test of the
/// 100-node frontier network is decided in 32 ms.
pub const CHECK_FLOPS: f64 = 2e10;

/// The check of the module docs within [`CHECK_FLOPS`]: the mean analysis (no theory) when
/// the configuration is stable.
pub fn check(
    weights: &CombinationWeights,
    data: &DataSpec,
    spec: &SchemeSpec,
) -> Result<SchemeAnalysis, StabilityError> {
    check_within(weights, data, spec, &mut Budget::new(CHECK_FLOPS))
}

/// [`check`] within `budget` (which a caller may cancel).
pub fn check_within(
    weights: &CombinationWeights,
    data: &DataSpec,
    spec: &SchemeSpec,
    budget: &mut Budget,
) -> Result<SchemeAnalysis, StabilityError> {
    let analysis = analyze_mean(weights, data, spec);
    if !analysis.mean_stable {
        return Err(unstable(spec.kind, &analysis));
    }
    mean_square(weights, data, spec, budget)?;
    Ok(analysis)
}

/// The per-node mean-square bound `2 / ((m + 2) r_u)`.
pub fn per_node_bound(data: &DataSpec) -> f64 {
    2.0 / ((data.dimension as f64 + 2.0) * data.regressor_variance)
}

fn mean_square(
    weights: &CombinationWeights,
    data: &DataSpec,
    spec: &SchemeSpec,
    budget: &mut Budget,
) -> Result<(), StabilityError> {
    let n = weights.len();
    let bound = per_node_bound(data);
    let above: Vec<String> = spec
        .mu
        .iter()
        .enumerate()
        .filter(|(_, mu)| **mu >= bound)
        .map(|(k, mu)| format!("{} (mu {mu})", k + 1))
        .collect();
    if above.is_empty() {
        // every node's own LMS is mean-square stable: so is the diffusion network (a convex
        // combination of stable nodes), and the recursion is not needed
        return Ok(());
    }
    let lambda = if spec.kind == SchemeKind::NoCooperation {
        DMatrix::identity(n, n)
    } else {
        weights.matrix().clone()
    };
    let refuse = |detail: String| StabilityError::MeanSquareUnstable {
        scheme: spec.kind.to_string(),
        detail,
        bound,
        nodes: format!("; above it: node(s) {}", above.join(", ")),
    };
    match Recursion::new(&lambda, data, &spec.mu, true).decide(budget) {
        Ok(Verdict::Stable { .. }) => Ok(()),
        Ok(Verdict::Unstable { lower }) => Err(refuse(format!(
            "the MSD recursion of diffusion LMS with these step sizes and weights diverges (its spectral radius is at least {lower:.6})"
        ))),
        Ok(Verdict::Edge { lower, upper }) => Err(refuse(format!(
            "the MSD recursion of diffusion LMS with these step sizes and weights is at the edge of stability (spectral radius between {lower:.9} and {upper:.9})"
        ))),
        Err(reason) => Err(StabilityError::Undecided {
            scheme: spec.kind.to_string(),
            reason,
            bound,
            nodes: above.join(", "),
        }),
    }
}

fn unstable(scheme: SchemeKind, a: &SchemeAnalysis) -> StabilityError {
    let mut detail = format!(
        "adaptation block rho(diag(1 - mu_k r_u) Lambda) = {}",
        a.adaptation_spectral_radius
    );
    if let Some(r) = a.reconstruction_spectral_radius {
        detail.push_str(&format!(", reconstruction block rho(I - S H) = {r}"));
    }
    if let Some(s) = a.reconstruction_step_factor {
        detail.push_str(&format!(", max_k |1 - sigma_k| = {s}"));
    }
    StabilityError::Unstable {
        scheme: scheme.to_string(),
        spectral_radius: a.spectral_radius,
        detail,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Scenario;

    fn spec(s: &Scenario, mu: Vec<f64>) -> SchemeSpec {
        SchemeSpec {
            mu,
            ..s.schemes[1].clone()
        }
    }

    #[test]
    fn the_paper_scheme_is_stable_and_mu_5_is_not() {
        let s = Scenario::paper_fig3();
        let a = check(&s.weights, &s.data, &s.schemes[1]).expect("stable");
        assert!(a.mean_stable);
        let mut mu = s.schemes[1].mu.clone();
        mu[0] = 5.0;
        let e = check(&s.weights, &s.data, &spec(&s, mu)).unwrap_err();
        assert!(
            matches!(e, StabilityError::MeanSquareUnstable { .. }),
            "{e}"
        );
        assert!(e.to_string().contains("node(s) 1 (mu 5)"), "{e}");
        let e = check(&s.weights, &s.data, &spec(&s, vec![25.0; 7])).unwrap_err();
        assert!(matches!(e, StabilityError::Unstable { .. }), "{e}");
    }
}
