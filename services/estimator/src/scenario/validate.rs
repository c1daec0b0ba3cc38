//! Checking raw input into a [`Scenario`] (graph, weights, data, schemes, attack, resilience)
//! and the defaults of what a file leaves out: the one path files and built-ins share.

use crate::attack::{Attack, AttackModel};
use crate::data::{DataSpec, NoiseSpec, TargetSpec};
use crate::error::ConfigError;
use crate::network::SchemeSpec;
use crate::per_node::PerNode;
use crate::resilience::Resilience;
use crate::scheme::SchemeKind;
use crate::topology::Topology;
use crate::weights::CombinationWeights;

use super::Scenario;
use super::raw::{RawData, RawDraw, RawScenario, RawTopology};

/// Defaults of files that leave them out.
pub const DEFAULT_ITERATIONS: u64 = 3000;
pub const DEFAULT_TRIALS: u64 = 100;
pub const DEFAULT_SEED: u64 = 1;

impl RawDraw {
    /// `None` for the distribution called `name` (`named` describes the accepted forms); the
    /// values otherwise, checked to have `len` entries that are finite and pass `ok`
    /// (described by `expected`).
    fn resolve(
        self,
        what: &str,
        (name, named): (&str, &'static str),
        len: usize,
        expected: &'static str,
        ok: impl Fn(f64) -> bool,
    ) -> Result<Option<Vec<f64>>, ConfigError> {
        match self {
            Self::Named(s) if s == name => Ok(None),
            Self::Named(s) => Err(ConfigError::out_of_range(what, named, s)),
            Self::Values(v) if v.len() != len => Err(ConfigError::WrongLength {
                what: what.to_string(),
                expected: len,
                got: v.len(),
            }),
            Self::Values(v) => match v.iter().find(|&&x| !(x.is_finite() && ok(x))) {
                Some(bad) => Err(ConfigError::out_of_range(what, expected, bad)),
                None => Ok(Some(v)),
            },
        }
    }
}

impl RawScenario {
    pub(super) fn validate(self, default_name: &str) -> Result<Scenario, ConfigError> {
        let topology = match self.topology {
            RawTopology::Paper {} => Topology::paper(),
            RawTopology::Edges { nodes, edges } => Topology::from_edges(nodes, &edges)?,
            RawTopology::Ring { nodes } => Topology::ring(nodes)?,
            RawTopology::Grid { rows, cols } => Topology::grid(rows, cols)?,
            RawTopology::RandomGeometric {
                nodes,
                radius,
                seed,
            } => Topology::random_geometric(nodes, radius, seed)?,
        };
        let n = topology.len();
        let weights = CombinationWeights::new(&self.combination.rule(), &topology)?;
        let data = self.data.validate(n)?;
        let m = data.dimension;
        if self.scheme.is_empty() {
            return Err(ConfigError::NoSchemes);
        }
        let attack = match self.attack {
            Some(raw) => Some(Attack::new(
                &raw.nodes,
                AttackModel::parse(&raw.model)?,
                raw.start.unwrap_or(1),
                raw.strength.unwrap_or(1.0),
                raw.target,
                n,
                m,
            )?),
            None => None,
        };
        // the nodes a resilience setting protects: the honest ones
        let honest_degrees: Vec<(usize, usize)> = (0..n)
            .filter(|&k| attack.as_ref().is_none_or(|a| !a.attacks(k)))
            .map(|k| (k, weights.neighbour_weights(k).len()))
            .collect();
        let mut schemes: Vec<SchemeSpec> = Vec::new();
        for raw in self.scheme {
            let kind = SchemeKind::parse_level(&raw.name, raw.level())?;
            kind.check(m)?;
            let (paper_sigma, paper_std) = kind.default_reconstruction();
            let label = raw.label.unwrap_or_else(|| kind.to_string());
            let mu = raw.mu.expand_positive(&format!("mu of {label}"), n)?;
            let sigma = raw
                .sigma
                .unwrap_or(PerNode::All(paper_sigma))
                .expand_positive(&format!("sigma of {label}"), n)?;
            let projection_std = raw.projection_std.unwrap_or(paper_std);
            if !(projection_std.is_finite() && projection_std > 0.0) {
                return Err(ConfigError::out_of_range(
                    format!("projection_std of {label}"),
                    "positive and finite",
                    projection_std,
                ));
            }
            if schemes.iter().any(|s| s.label == label) {
                return Err(ConfigError::DuplicateLabel(label));
            }
            let resilience = raw
                .resilience
                .map_or_else(Resilience::default, |r| r.resilience());
            resilience
                .check(honest_degrees.iter().copied())
                .map_err(|e| ConfigError::Resilience {
                    label: label.clone(),
                    reason: e.to_string(),
                })?;
            schemes.push(SchemeSpec {
                label,
                kind,
                mu,
                sigma,
                projection_std,
                resilience,
            });
        }
        let iterations = self.iterations.unwrap_or(DEFAULT_ITERATIONS);
        let trials = self.trials.unwrap_or(DEFAULT_TRIALS);
        if iterations == 0 {
            return Err(ConfigError::out_of_range("iterations", "at least 1", 0));
        }
        if trials == 0 {
            return Err(ConfigError::out_of_range("trials", "at least 1", 0));
        }
        Ok(Scenario {
            name: self.name.unwrap_or_else(|| default_name.to_string()),
            iterations,
            trials,
            seed: self.seed.unwrap_or(DEFAULT_SEED),
            topology,
            weights,
            data,
            schemes,
            attack,
        })
    }
}

impl RawData {
    fn validate(self, n: usize) -> Result<DataSpec, ConfigError> {
        let m = self.dimension;
        if m == 0 {
            return Err(ConfigError::out_of_range("data.dimension", "at least 1", 0));
        }
        if !(self.regressor_variance.is_finite() && self.regressor_variance > 0.0) {
            return Err(ConfigError::out_of_range(
                "data.regressor_variance",
                "positive and finite",
                self.regressor_variance,
            ));
        }
        if !(self.noise_scale.is_finite() && self.noise_scale >= 0.0) {
            return Err(ConfigError::out_of_range(
                "data.noise_scale",
                "non-negative and finite",
                self.noise_scale,
            ));
        }
        let beta = match self.beta.resolve(
            "data.beta",
            ("uniform", "\"uniform\" or a list"),
            n,
            "non-negative and finite",
            |b| b >= 0.0,
        )? {
            None => NoiseSpec::Uniform,
            Some(v) => NoiseSpec::Fixed(v),
        };
        let target = match self.target.resolve(
            "data.target",
            ("gaussian", "\"gaussian\" or a list"),
            m,
            "finite",
            |_| true,
        )? {
            None => TargetSpec::Gaussian,
            Some(v) => TargetSpec::Fixed(v),
        };
        if !(self.drift.is_finite() && self.drift >= 0.0) {
            return Err(ConfigError::out_of_range(
                "data.drift",
                "non-negative and finite",
                self.drift,
            ));
        }
        Ok(DataSpec {
            dimension: m,
            regressor_variance: self.regressor_variance,
            noise_scale: self.noise_scale,
            beta,
            target,
            drift: self.drift,
        })
    }
}
