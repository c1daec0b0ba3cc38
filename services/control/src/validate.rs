//! Validation: the only way to a [`ValidConfig`], the only kind of config that is distributed.
//!
//! Everything is checked before anything changes (the linfa `Valid*` pattern): lengths, `mu`
//! and `sigma` positive and finite, the compression level in range ([`SchemeKind::check`]:
//! `r` and `coords` in `1..=m`, `bits` in `2..=16`, `batch` in `1..=1024`), the combination
//! matrix stochastic, non-negative and inside the graph (the estimator's own
//! [`CombinationWeights`] checks), and finally stability in the mean and in the mean square
//! by the estimator's [`stability::check`] (and the revoked set by [`revocation::check`]),
//! the same functions every node runs on a
//! configuration it receives over zenoh (so a setting refused here is refused there too). The
//! analysis is kept with the config, so `GET /v1/analysis` costs nothing.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use diffusion_estimator::analysis::{SchemeAnalysis, THEORY_FLOPS, with_theory};
use diffusion_estimator::mean_square::Budget;
use diffusion_estimator::network::SchemeSpec;
use diffusion_estimator::resilience::Resilience;
use diffusion_estimator::revocation;
use diffusion_estimator::scheme::SchemeKind;
use diffusion_estimator::stability::{self, StabilityError};
use diffusion_estimator::weights::CombinationWeights;
use diffusion_estimator::{ConfigError, Scenario};
use thiserror::Error;

use crate::config::NetworkConfig;

/// Why a configuration was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum Invalid {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Stability(#[from] StabilityError),
    #[error("revoked: {0}")]
    Revoked(String),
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

    /// Telemetry reports per second per node.
    pub fn telemetry_hz(&self) -> f64 {
        self.config.telemetry_hz
    }

    /// This configuration at another telemetry rate (checked; the rate does not change
    /// stability).
    pub fn with_telemetry_hz(mut self, hz: f64) -> Result<Self, Invalid> {
        check_telemetry_hz(hz)?;
        self.config.telemetry_hz = hz;
        Ok(self)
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
    validate_within(config, scenario, &AtomicBool::new(false))
}

/// [`validate`], stopped (a [`StabilityError::Undecided`] refusal) at the next step of the
/// numerical work once `cancel` is set: a caller that gave up on the answer leaves no work
/// running behind it.
pub fn validate_within(
    config: NetworkConfig,
    scenario: &Arc<Scenario>,
    cancel: &AtomicBool,
) -> Result<ValidConfig, Invalid> {
    let n = scenario.nodes();
    let m = scenario.dimension();
    config.scheme.check(m)?;
    ConfigError::check_per_node("mu", &config.mu, n)?;
    ConfigError::check_per_node("sigma", &config.sigma, n)?;
    let std = config.projection_std;
    if !(std.is_finite() && std > 0.0) {
        return Err(ConfigError::out_of_range("projection_std", "positive and finite", std).into());
    }
    check_telemetry_hz(config.telemetry_hz)?;
    check_resilience(config.resilience, scenario)?;
    check_revoked(&config.revoked, scenario)?;
    let weights = CombinationWeights::new(&config.combination.rule(), &scenario.topology)?;
    finish(config, weights, scenario, cancel)
}

/// A resilience that every node can run: `F` below each node's neighbour count (the API
/// cannot know which nodes are honest, so it protects them all), `W` in
/// `1..=`[`MAX_RESILIENCE_WINDOW`](diffusion_proto::MAX_RESILIENCE_WINDOW).
fn check_resilience(r: Resilience, scenario: &Scenario) -> Result<(), ConfigError> {
    let max = diffusion_proto::MAX_RESILIENCE_WINDOW;
    if r.window > max {
        return Err(ConfigError::out_of_range(
            "resilience.window",
            "in 1..=4096 samples",
            r.window,
        ));
    }
    let t = &scenario.topology;
    r.check((0..t.len()).map(|k| (k, t.neighbours(k).len())))
        .map_err(|e| ConfigError::Resilience {
            label: "the network".into(),
            reason: e.to_string(),
        })
}

/// A revoked set of this deployment's identities that leaves every node it does not revoke
/// a neighbour it does not revoke ([`revocation::check`], which every node runs too). The
/// control service cannot revoke itself, nor a router (the routers enforce the revocation).
fn check_revoked(
    revoked: &std::collections::BTreeSet<String>,
    scenario: &Scenario,
) -> Result<(), Invalid> {
    let n = scenario.nodes();
    let max = diffusion_proto::MAX_REVOKED;
    if revoked.len() > max {
        return Err(Invalid::Revoked(format!(
            "{} identities, more than the limit of {max}",
            revoked.len()
        )));
    }
    let numbered = |name: &str, prefix: &str| -> Option<usize> {
        let k: usize = name.strip_prefix(prefix)?.parse().ok()?;
        (1..=n).contains(&k).then_some(k)
    };
    let mut nodes = Vec::new();
    for name in revoked {
        let shown: String = name.escape_debug().take(80).collect();
        if let Some(k) = numbered(name, "node-") {
            nodes.push(k - 1);
        } else if numbered(name, "sensor-").is_some() || name == "dashboard" || name == "observer" {
        } else if name == "control" {
            return Err(Invalid::Revoked(
                "`control` cannot revoke itself: issue the control service a new certificate instead".into(),
            ));
        } else if name == "router" || name.starts_with("router-") {
            return Err(Invalid::Revoked(format!(
                "`{shown}`: a router cannot be revoked here (the routers enforce revocation): stop it and issue it a new certificate"
            )));
        } else {
            return Err(Invalid::Revoked(format!(
                "`{shown}` is not an identity of this network: node-1..node-{n}, sensor-1..sensor-{n}, dashboard or observer"
            )));
        }
    }
    revocation::check(&scenario.topology, &nodes).map_err(|e| Invalid::Revoked(e.to_string()))
}

/// A telemetry rate within [`TELEMETRY_HZ_RANGE`](diffusion_proto::telemetry::TELEMETRY_HZ_RANGE).
fn check_telemetry_hz(hz: f64) -> Result<(), ConfigError> {
    diffusion_proto::telemetry::check_telemetry_hz(hz)
        .map(|_| ())
        .map_err(|_| ConfigError::out_of_range("telemetry_hz", "1..=1000 reports per second", hz))
}

/// The configuration scheme `scheme` of `scenario` starts with, with the scenario's weights
/// exactly (version 0 of a network must equal what its nodes were started with).
pub fn initial(scenario: &Arc<Scenario>, scheme: usize) -> Result<ValidConfig, Invalid> {
    let config = NetworkConfig::from_scenario(scenario, scheme)?;
    let valid = validate(config, scenario)?;
    if valid.weights.matrix() == scenario.weights.matrix() {
        return Ok(valid);
    }
    finish(
        valid.config,
        scenario.weights.clone(),
        scenario,
        &AtomicBool::new(false),
    )
}

/// The stability check within its work bound, then the theory within its own (absent when it
/// does not fit).
fn finish(
    config: NetworkConfig,
    weights: CombinationWeights,
    scenario: &Arc<Scenario>,
    cancel: &AtomicBool,
) -> Result<ValidConfig, Invalid> {
    let spec = spec_of(&config);
    let mut budget = Budget::new(stability::CHECK_FLOPS).cancelled_by(cancel);
    let analysis = stability::check_within(&weights, &scenario.data, &spec, &mut budget)?;
    let mut budget = Budget::new(THEORY_FLOPS).cancelled_by(cancel);
    let analysis = with_theory(analysis, &weights, &scenario.data, &spec, &mut budget);
    Ok(ValidConfig {
        config,
        weights,
        analysis,
        scenario: Arc::clone(scenario),
    })
}

fn spec_of(config: &NetworkConfig) -> SchemeSpec {
    SchemeSpec {
        label: config.scheme.to_string(),
        kind: config.scheme,
        mu: config.mu.clone(),
        sigma: config.sigma.clone(),
        projection_std: config.projection_std,
        resilience: config.resilience,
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
            let a = diffusion_estimator::analysis::analyze_scheme(
                &CombinationWeights::new(&c.combination.rule(), &s.topology).unwrap(),
                &s.data,
                &spec_of(&c),
            );
            assert!(a.mean_stable, "{scheme}: {a:?}");
            let e = validate(c, &s).unwrap_err();
            assert!(
                matches!(
                    e,
                    Invalid::Stability(StabilityError::MeanSquareUnstable { .. })
                ),
                "{e}"
            );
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
