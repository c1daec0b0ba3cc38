//! Validation: the only way to a [`ValidConfig`], the only kind of config that is distributed.
//!
//! Everything is checked before anything changes (the linfa `Valid*` pattern): lengths, `mu`
//! and `sigma` positive and finite, the compression level in range ([`SchemeKind::check`]:
//! `r` and `coords` in `1..=m`, `bits` in `2..=16`, `batch` in `1..=1024`), the combination
//! matrix stochastic, non-negative and inside the graph (the estimator's own
//! [`CombinationWeights`] checks), and finally mean stability by the same analysis
//! `diffusion analyze` runs ([`analyze_scheme`]). A mean-unstable network would diverge on the live nodes, so it is
//! refused with the spectral radius in the message. Mean stability is not enough, though:
//! `mu` between the mean-square and the mean bounds keeps the mean estimate stable while its
//! MSD grows without bound (a fuzzing run found `mu = 5` on one node of the paper network:
//! MSD +1200 dB within 3000 iterations). So the adaptation must also be stable in the mean
//! square: the second-order recursion of diffusion LMS with these step sizes and weights
//! ([`steady_state_msd`], Gaussian regressors, exact for `full`) must converge, for networks
//! up to [`THEORY_MAX_NODES`]; larger ones must meet the per-node sufficient condition
//! `mu_k < 2 / ((m + 2) r_u)` (each node's own LMS mean-square stable). A configuration that
//! meets that condition is accepted at once (the recursion is only run when some node exceeds
//! it: a tiny `mu` would otherwise take millions of recursion steps to converge). The analysis is kept
//! with the config, so `GET /v1/analysis` costs nothing.
//!
//! The compressed schemes are all checked alike, as `single-bit-sign` always was: the range
//! of their level, then the estimator's mean-stability analysis as it stands for the scheme
//! (for `adaptive-single-bit`, `quantized-differential`, `batched-single-bit` and
//! `partial-diffusion` it covers the adaptation block only; its `note` says why), then the
//! same mean-square check with the combination weights.

use std::sync::Arc;

use diffusion_estimator::analysis::{
    SchemeAnalysis, THEORY_MAX_NODES, analyze_scheme, steady_state_msd,
};
use diffusion_estimator::network::SchemeSpec;
use diffusion_estimator::scheme::SchemeKind;
use diffusion_estimator::weights::CombinationWeights;
use diffusion_estimator::{ConfigError, Scenario};
use nalgebra::DMatrix;
use thiserror::Error;

use crate::config::NetworkConfig;

/// Why a configuration was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum Invalid {
    #[error(transparent)]
    Config(#[from] ConfigError),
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
}

/// A configuration that passed [`validate`]: its checked weights and its analysis, on the
/// scenario (graph, data model) it belongs to.
#[derive(Debug, Clone)]
pub struct ValidConfig {
    config: NetworkConfig,
    weights: CombinationWeights,
    analysis: SchemeAnalysis,
    scenario: Arc<Scenario>,
}

impl ValidConfig {
    pub fn config(&self) -> &NetworkConfig {
        &self.config
    }

    pub fn scheme(&self) -> SchemeKind {
        self.config.scheme
    }

    /// `mu_k` of node `k` at index `k - 1`.
    pub fn mu(&self) -> &[f64] {
        &self.config.mu
    }

    /// `sigma_k` of sender `k` at index `k - 1`.
    pub fn sigma(&self) -> &[f64] {
        &self.config.sigma
    }

    pub fn projection_std(&self) -> f64 {
        self.config.projection_std
    }

    /// The checked combination matrix.
    pub fn weights(&self) -> &CombinationWeights {
        &self.weights
    }

    /// The combination matrix row-major (row `i`: node `i + 1`'s weights), as the wire's
    /// `NetworkConfig.weights` carries it.
    pub fn weights_row_major(&self) -> Vec<f64> {
        let m = self.weights.matrix();
        (0..m.nrows())
            .flat_map(|i| (0..m.ncols()).map(move |k| m[(i, k)]))
            .collect()
    }

    /// Mean stability and theory of this configuration.
    pub fn analysis(&self) -> &SchemeAnalysis {
        &self.analysis
    }

    /// The scenario the configuration was checked against (its graph and data model).
    pub fn base(&self) -> &Arc<Scenario> {
        &self.scenario
    }

    pub fn nodes(&self) -> usize {
        self.scenario.nodes()
    }

    pub fn dimension(&self) -> usize {
        self.scenario.dimension()
    }

    /// Payload bits one node sends per iteration under this configuration.
    pub fn payload_bits_per_node_iteration(&self) -> u64 {
        self.config.scheme.payload_bits(self.dimension())
    }

    /// The scheme as the estimator's [`SchemeSpec`] (label: the scheme's column name).
    pub fn spec(&self) -> SchemeSpec {
        spec_of(&self.config)
    }

    /// The base scenario running this configuration as its only scheme (index 0) with these
    /// weights: what a node needs to build its `NodeCore` for this version.
    pub fn scenario(&self) -> Scenario {
        Scenario {
            weights: self.weights.clone(),
            schemes: vec![self.spec()],
            ..(*self.scenario).clone()
        }
    }
}

/// Checks `config` against `scenario`'s graph and data model.
pub fn validate(config: NetworkConfig, scenario: &Arc<Scenario>) -> Result<ValidConfig, Invalid> {
    let n = scenario.nodes();
    let m = scenario.dimension();
    config.scheme.check(m)?;
    ConfigError::check_per_node("mu", &config.mu, n)?;
    ConfigError::check_per_node("sigma", &config.sigma, n)?;
    let std = config.projection_std;
    if !(std.is_finite() && std > 0.0) {
        return Err(ConfigError::out_of_range("projection_std", "positive and finite", std).into());
    }
    let weights = CombinationWeights::new(&config.combination.rule(), &scenario.topology)?;
    finish(config, weights, scenario)
}

/// The configuration scheme `scheme` of `scenario` starts with, with the scenario's weights
/// exactly (version 0 of a network must equal what its nodes were started with).
pub fn initial(scenario: &Arc<Scenario>, scheme: usize) -> Result<ValidConfig, Invalid> {
    let config = NetworkConfig::from_scenario(scenario, scheme)?;
    let valid = validate(config, scenario)?;
    if valid.weights.matrix() == scenario.weights.matrix() {
        return Ok(valid);
    }
    finish(valid.config, scenario.weights.clone(), scenario)
}

fn finish(
    config: NetworkConfig,
    weights: CombinationWeights,
    scenario: &Arc<Scenario>,
) -> Result<ValidConfig, Invalid> {
    let analysis = analyze_scheme(&weights, &scenario.data, &spec_of(&config));
    if !analysis.mean_stable {
        return Err(unstable(config.scheme, &analysis));
    }
    mean_square(&config, &weights, scenario)?;
    Ok(ValidConfig {
        config,
        weights,
        analysis,
        scenario: Arc::clone(scenario),
    })
}

/// The mean-square check of the module docs.
fn mean_square(
    config: &NetworkConfig,
    weights: &CombinationWeights,
    scenario: &Scenario,
) -> Result<(), Invalid> {
    let data = &scenario.data;
    let n = weights.len();
    let bound = 2.0 / ((data.dimension as f64 + 2.0) * data.regressor_variance);
    let above: Vec<String> = config
        .mu
        .iter()
        .enumerate()
        .filter(|(_, mu)| **mu >= bound)
        .map(|(k, mu)| format!("{} (mu {mu})", k + 1))
        .collect();
    let nodes = if above.is_empty() {
        String::new()
    } else {
        format!("; above it: node(s) {}", above.join(", "))
    };
    let refuse = |detail: String| Invalid::MeanSquareUnstable {
        scheme: config.scheme.to_string(),
        detail,
        bound,
        nodes: nodes.clone(),
    };
    if above.is_empty() {
        // every node's own LMS is mean-square stable: so is the diffusion network (a convex
        // combination of stable nodes), and the recursion (slow for tiny mu) is not needed
        return Ok(());
    }
    if n <= THEORY_MAX_NODES {
        let lambda = if config.scheme == SchemeKind::NoCooperation {
            DMatrix::identity(n, n)
        } else {
            weights.matrix().clone()
        };
        if steady_state_msd(&lambda, data, &config.mu, true).is_none() {
            return Err(refuse(
                "the MSD recursion of diffusion LMS with these step sizes and weights diverges"
                    .into(),
            ));
        }
    } else if !above.is_empty() {
        return Err(refuse(format!(
            "{n} nodes is beyond the exact recursion ({THEORY_MAX_NODES}), and the per-node condition fails"
        )));
    }
    Ok(())
}

fn spec_of(config: &NetworkConfig) -> SchemeSpec {
    SchemeSpec {
        label: config.scheme.to_string(),
        kind: config.scheme,
        mu: config.mu.clone(),
        sigma: config.sigma.clone(),
        projection_std: config.projection_std,
    }
}

fn unstable(scheme: SchemeKind, a: &SchemeAnalysis) -> Invalid {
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
    Invalid::Unstable {
        scheme: scheme.to_string(),
        spectral_radius: a.spectral_radius,
        detail,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Combination;

    fn paper() -> Arc<Scenario> {
        Arc::new(Scenario::paper_fig3())
    }

    #[test]
    fn the_new_schemes_at_their_extreme_levels_are_valid() {
        let s = paper();
        let good = initial(&s, 1).unwrap().config().clone();
        for scheme in [
            SchemeKind::AdaptiveSingleBit,
            SchemeKind::QuantizedDifferential { bits: 2 },
            SchemeKind::QuantizedDifferential { bits: 16 },
            SchemeKind::PartialDiffusion { coords: 1 },
            SchemeKind::PartialDiffusion { coords: 6 },
            SchemeKind::BatchedSingleBit { batch: 1 },
            SchemeKind::BatchedSingleBit { batch: 1024 },
        ] {
            let mut c = good.clone();
            c.scheme = scheme;
            (c.sigma, c.projection_std) = {
                let (sigma, std) = scheme.default_reconstruction();
                (vec![sigma; 7], std)
            };
            let v = validate(c, &s).unwrap_or_else(|e| panic!("{scheme}: {e}"));
            assert!(v.analysis().mean_stable, "{scheme}");
            assert_eq!(v.scenario().schemes[0].kind, scheme);
        }
    }

    #[test]
    fn every_paper_scheme_is_valid_and_initial_weights_are_exact() {
        let s = paper();
        for i in 0..s.schemes.len() {
            let v = initial(&s, i).unwrap();
            assert_eq!(v.weights().matrix(), s.weights.matrix());
            assert!(v.analysis().mean_stable);
            assert_eq!(v.scenario().schemes[0].kind, s.schemes[i].kind);
            assert_eq!(v.weights_row_major().len(), 49);
        }
    }

    #[test]
    fn refusals() {
        let s = paper();
        let good = initial(&s, 1).unwrap().config().clone();
        let check = |f: &dyn Fn(&mut NetworkConfig)| {
            let mut c = good.clone();
            f(&mut c);
            validate(c, &s).unwrap_err().to_string()
        };
        let e = check(&|c| c.mu = vec![25.0; 7]);
        assert!(e.contains("spectral radius 1.5"), "{e}");
        assert!(check(&|c| c.mu[3] = -0.1).contains("mu of node 4 must be positive"));
        assert!(check(&|c| c.sigma[0] = 0.0).contains("sigma of node 1"));
        assert!(check(&|c| c.mu.pop().map(drop).unwrap_or(())).contains("7"));
        assert!(check(&|c| c.scheme = SchemeKind::ReducedDim { r: 7 }).contains("1..=6"));
        assert!(check(&|c| c.scheme = SchemeKind::ReducedDim { r: 0 }).contains("1..=6"));
        for (scheme, says) in [
            (
                SchemeKind::PartialDiffusion { coords: 0 },
                "partial-diffusion coords must be in 1..=m",
            ),
            (SchemeKind::PartialDiffusion { coords: 7 }, "got 7"),
            (
                SchemeKind::QuantizedDifferential { bits: 1 },
                "quantized-differential bits must be in 2..=16",
            ),
            (SchemeKind::QuantizedDifferential { bits: 17 }, "got 17"),
            (
                SchemeKind::BatchedSingleBit { batch: 0 },
                "batched-single-bit batch must be in 1..=1024",
            ),
            (SchemeKind::BatchedSingleBit { batch: 1025 }, "got 1025"),
        ] {
            let e = check(&|c| c.scheme = scheme);
            assert!(e.contains(says), "{scheme}: {e}");
        }
        assert!(check(&|c| c.projection_std = f64::INFINITY).contains("projection_std"));
        assert!(
            check(&|c| c.combination = Combination::ScaledMetropolis { alpha: 2.0 })
                .contains("alpha")
        );
        let e = check(&|c| {
            c.scheme = SchemeKind::ReducedDim { r: 2 };
            c.sigma = vec![2.5; 7];
        });
        assert!(e.contains("unstable"), "{e}");
    }

    /// `mu = 5` on node 1 is stable in the mean (spectral radius 0.965) but not in the mean
    /// square: on the live network its MSD grew by ~1200 dB in 3000 iterations.
    #[test]
    fn mean_square_unstable_step_sizes_are_refused() {
        let s = paper();
        let good = initial(&s, 1).unwrap().config().clone();
        let bound = 2.0 / ((s.dimension() as f64 + 2.0) * s.data.regressor_variance);
        for scheme in [
            SchemeKind::Full,
            SchemeKind::SingleBitProjection,
            SchemeKind::NoCooperation,
            SchemeKind::AdaptiveSingleBit,
            SchemeKind::QuantizedDifferential { bits: 2 },
            SchemeKind::PartialDiffusion { coords: 1 },
            SchemeKind::BatchedSingleBit { batch: 4 },
        ] {
            let mut c = good.clone();
            c.scheme = scheme;
            c.mu[0] = 5.0;
            let a = analyze_scheme(
                &CombinationWeights::new(&c.combination.rule(), &s.topology).unwrap(),
                &s.data,
                &spec_of(&c),
            );
            assert!(a.mean_stable, "{scheme}: {a:?}");
            let e = validate(c, &s).unwrap_err();
            assert!(matches!(e, Invalid::MeanSquareUnstable { .. }), "{e}");
            let text = e.to_string();
            assert!(
                text.contains("mean square") && text.contains("node(s) 1 (mu 5)"),
                "{text}"
            );
        }
        // just below the per-node bound every node is fine, and so is a tiny mu (whose
        // recursion would need ~1e7 steps), at once
        let mut c = good.clone();
        c.mu = vec![0.9 * bound; 7];
        validate(c, &s).unwrap();
        let mut c = good.clone();
        c.mu = vec![1e-5; 7];
        c.mu[0] = 1e-3;
        validate(c, &s).unwrap();
    }
}
