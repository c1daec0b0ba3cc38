//! Configuration versions: what one is ([`NodeParams`], and [`Version`], a node's own share of
//! it), the history a node keeps ([`CONFIG_HISTORY`]), and learning and switching to one
//! ([`NodeCore::add_config`], [`NodeCore::switch_to`], [`ReconfigureError`]).
//!
//! Separate from the rest of the node because it changes the node's configuration, not its
//! estimate: everything else reads the current version, only this file replaces it. The
//! continuity rule a switch applies is in [`replica`](super::replica), which receivers share.

use thiserror::Error;

use super::NodeCore;
use super::replica::{Target, carried_replica, decoder_at};
use crate::error::ConfigError;
use crate::resilience::Resilience;
use crate::scenario::Scenario;
use crate::scheme::{Encoder, SchemeKind};
use crate::weights::CombinationWeights;

/// How many configuration versions a node remembers (the newest ones).
pub const CONFIG_HISTORY: usize = 8;

/// Why a configuration was not added or switched to. Nothing changes then.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ReconfigureError {
    #[error("configuration version {0} is not known to this node")]
    UnknownVersion(u64),
    /// Older than the node's current version (switching), or than the oldest it keeps while
    /// its history is full (adding).
    #[error("configuration version {got} is older than version {current}")]
    Older { current: u64, got: u64 },
    #[error("configuration version {0} is already known with other parameters")]
    Conflicting(u64),
    #[error("configuration version {version} does not fit this node: {reason}")]
    Invalid { version: u64, reason: ConfigError },
    /// Further past the newest version known than
    /// [`InputLimits::max_version_jump`](crate::limits::InputLimits::max_version_jump).
    #[error(
        "configuration version {got} is implausibly far past version {newest} (limit {limit}): refused"
    )]
    Implausible { newest: u64, got: u64, limit: u64 },
}

/// What a node needs of one configuration version: the scheme and, for all `N` nodes, `mu`,
/// `sigma` (a receiver decodes with its *sender's* `sigma`) and the combination weights (the
/// node takes its row).
#[derive(Debug, Clone, PartialEq)]
pub struct NodeParams {
    version: u64,
    kind: SchemeKind,
    mu: Vec<f64>,
    sigma: Vec<f64>,
    projection_std: f64,
    weights: CombinationWeights,
    /// The resilient combination (off unless set with [`with_resilience`](Self::with_resilience)).
    resilience: Resilience,
}

impl NodeParams {
    /// Checks the lengths (`mu` and `sigma` have one value per node of `weights`) and that
    /// `mu`, `sigma` and `projection_std` are positive and finite and `r >= 1`. Whether it fits
    /// a node (node count, `r <= m`, weights inside its graph) is checked by
    /// [`NodeCore::add_config`].
    pub fn new(
        version: u64,
        kind: SchemeKind,
        mu: Vec<f64>,
        sigma: Vec<f64>,
        projection_std: f64,
        weights: CombinationWeights,
    ) -> Result<Self, ConfigError> {
        let n = weights.len();
        ConfigError::check_per_node("mu", &mu, n)?;
        ConfigError::check_per_node("sigma", &sigma, n)?;
        if !(projection_std.is_finite() && projection_std > 0.0) {
            return Err(ConfigError::out_of_range(
                "projection_std",
                "positive and finite",
                projection_std,
            ));
        }
        if kind == (SchemeKind::ReducedDim { r: 0 }) {
            return Err(ConfigError::out_of_range("reduced-dim r", "at least 1", 0));
        }
        Ok(Self {
            version,
            kind,
            mu,
            sigma,
            projection_std,
            weights,
            resilience: Resilience::default(),
        })
    }

    /// The same with the resilient combination `resilience` (checked against each node's
    /// neighbour count by [`NodeCore::add_config`]).
    pub fn with_resilience(mut self, resilience: Resilience) -> Self {
        self.resilience = resilience;
        self
    }

    pub fn resilience(&self) -> Resilience {
        self.resilience
    }

    /// Scheme `scheme` of a checked scenario, with the scenario's weights, as version `version`.
    ///
    /// # Panics
    /// If `scheme` is not an index of `scenario.schemes` (like [`NodeCore::new`]).
    pub fn from_scenario(scenario: &Scenario, scheme: usize, version: u64) -> Self {
        let spec = &scenario.schemes[scheme];
        Self {
            version,
            kind: spec.kind,
            mu: spec.mu.clone(),
            sigma: spec.sigma.clone(),
            projection_std: spec.projection_std,
            weights: scenario.weights.clone(),
            resilience: spec.resilience,
        }
    }

    pub fn version(&self) -> u64 {
        self.version
    }

    pub fn kind(&self) -> SchemeKind {
        self.kind
    }

    pub fn mu(&self) -> &[f64] {
        &self.mu
    }

    pub fn sigma(&self) -> &[f64] {
        &self.sigma
    }

    pub fn projection_std(&self) -> f64 {
        self.projection_std
    }

    pub fn weights(&self) -> &CombinationWeights {
        &self.weights
    }

    /// This version as a [`SchemeSpec`](crate::network::SchemeSpec) (labelled by its scheme),
    /// for the analysis and [`stability::check`](crate::stability::check).
    pub fn spec(&self) -> crate::network::SchemeSpec {
        crate::network::SchemeSpec {
            label: self.kind.to_string(),
            kind: self.kind,
            mu: self.mu.clone(),
            sigma: self.sigma.clone(),
            projection_std: self.projection_std,
            resilience: self.resilience,
        }
    }
}

/// One version as one node uses it (its own values and, per neighbour slot, `lambda_ik` and
/// the neighbour's `sigma_k`): `O(degree)`, whatever `N`.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Version {
    pub(super) version: u64,
    pub(super) kind: SchemeKind,
    pub(super) projection_std: f64,
    pub(super) mu: f64,
    pub(super) sigma: f64,
    pub(super) self_weight: f64,
    /// `(lambda_ik, sigma_k)` per neighbour slot.
    pub(super) neighbours: Vec<(f64, f64)>,
    pub(super) resilience: Resilience,
}

impl Version {
    /// Node `index`'s share of a version, for its neighbours `slots` (sorted).
    #[allow(clippy::too_many_arguments)] // the pieces of a NodeParams or a SchemeSpec
    pub(super) fn of(
        index: usize,
        slots: &[usize],
        m: usize,
        version: u64,
        kind: SchemeKind,
        mu: &[f64],
        sigma: &[f64],
        projection_std: f64,
        weights: &CombinationWeights,
        resilience: Resilience,
    ) -> Result<Self, ConfigError> {
        let n = weights.len();
        if index >= n {
            return Err(ConfigError::WrongLength {
                what: "combination matrix".into(),
                expected: index + 1,
                got: n,
            });
        }
        for (what, values) in [("mu", mu), ("sigma", sigma)] {
            if values.len() != n {
                return Err(ConfigError::WrongLength {
                    what: what.to_string(),
                    expected: n,
                    got: values.len(),
                });
            }
        }
        kind.check(m)?;
        if let Some(&(k, value)) = weights
            .neighbour_weights(index)
            .iter()
            .find(|(k, _)| slots.binary_search(k).is_err())
        {
            return Err(ConfigError::WeightOutsideGraph {
                row: index + 1,
                col: k + 1,
                value,
            });
        }
        if let Some(&k) = slots.iter().find(|&&k| k >= n) {
            return Err(ConfigError::WrongLength {
                what: "combination matrix".into(),
                expected: k + 1,
                got: n,
            });
        }
        let dense = weights.matrix();
        Ok(Self {
            version,
            kind,
            projection_std,
            mu: mu[index],
            sigma: sigma[index],
            self_weight: weights.self_weight(index),
            neighbours: slots
                .iter()
                .map(|&k| (dense[(index, k)], sigma[k]))
                .collect(),
            resilience,
        })
    }
}

/// The state every neighbour holds of this node at the boundary after iteration `t`, kept while
/// the node switches at that boundary (several switches act as one).
#[derive(Debug, Clone)]
pub(super) struct Boundary {
    t: u64,
    kind: SchemeKind,
    held: Vec<f64>,
}

impl NodeCore {
    /// The newest configuration version this node knows.
    pub fn newest_version(&self) -> u64 {
        self.history.last().map_or(self.current.version, |v| {
            v.version.max(self.current.version)
        })
    }

    /// The node's own current configuration version: the one its next updates belong to.
    pub fn config_version(&self) -> u64 {
        self.current.version
    }

    /// Whether the node knows configuration `version` (can decode updates of it, switch to it).
    pub fn knows_version(&self, version: u64) -> bool {
        self.version(version).is_some()
    }

    pub(super) fn version(&self, version: u64) -> Option<&Version> {
        if self.current.version == version {
            return Some(&self.current);
        }
        self.history.iter().find(|v| v.version == version)
    }

    /// The scheme of configuration `version`, if this node knows it.
    pub fn version_kind(&self, version: u64) -> Option<SchemeKind> {
        self.version(version).map(|v| v.kind)
    }

    /// Remembers configuration `params` (for switching to it and for decoding neighbours'
    /// updates of it). Adding a known version again with the same parameters does nothing;
    /// versions may arrive out of order; only the newest [`CONFIG_HISTORY`] are kept (the
    /// node's current one is kept regardless). Refuses, changing nothing, a version known with
    /// other parameters or one that does not fit this node: another node count, `r > m`,
    /// weights on links the node does not have.
    pub fn add_config(&mut self, params: &NodeParams) -> Result<(), ReconfigureError> {
        let invalid = |reason| ReconfigureError::Invalid {
            version: params.version,
            reason,
        };
        let newest = self.newest_version();
        if !self.limits.version_ok(newest, params.version) {
            return Err(ReconfigureError::Implausible {
                newest,
                got: params.version,
                limit: self.limits.max_version_jump,
            });
        }
        if params.weights.len() != self.nodes {
            return Err(invalid(ConfigError::WrongLength {
                what: "combination matrix".into(),
                expected: self.nodes,
                got: params.weights.len(),
            }));
        }
        let slots: Vec<usize> = self.neighbours.iter().map(|n| n.index).collect();
        // a scenario checks F against its honest nodes only; a configuration from the
        // network is checked by every node against its own neighbours
        params
            .resilience
            .check([(self.index, slots.len())])
            .map_err(|e| {
                invalid(ConfigError::Resilience {
                    label: params.kind.to_string(),
                    reason: e.to_string(),
                })
            })?;
        let version = Version::of(
            self.index,
            &slots,
            self.m,
            params.version,
            params.kind,
            &params.mu,
            &params.sigma,
            params.projection_std,
            &params.weights,
            params.resilience,
        )
        .map_err(invalid)?;
        if let Some(known) = self.version(params.version) {
            return if *known == version {
                Ok(())
            } else {
                Err(ReconfigureError::Conflicting(params.version))
            };
        }
        if self.history.len() >= CONFIG_HISTORY && version.version < self.history[0].version {
            return Err(ReconfigureError::Older {
                current: self.history[0].version,
                got: version.version,
            });
        }
        let at = self
            .history
            .partition_point(|v| v.version < version.version);
        self.history.insert(at, version);
        if self.history.len() > CONFIG_HISTORY {
            self.history.remove(0);
        }
        Ok(())
    }

    /// Switches the node to configuration `version` at its iteration boundary (before the
    /// next `adapt_and_encode`): its `mu`, weights, encoder and own replica (by the continuity
    /// rule of the module docs). The current version again is a no-op; an older or unknown one
    /// is refused and changes nothing.
    pub fn switch_to(&mut self, version: u64) -> Result<(), ReconfigureError> {
        let current = self.current.version;
        if version == current {
            return Ok(());
        }
        if version < current {
            return Err(ReconfigureError::Older {
                current,
                got: version,
            });
        }
        let next = self
            .version(version)
            .cloned()
            .ok_or(ReconfigureError::UnknownVersion(version))?;
        // what every neighbour holds of us now (kept over several switches at this boundary)
        if self.boundary.as_ref().is_none_or(|b| b.t != self.t) {
            self.boundary = Some(Boundary {
                t: self.t,
                kind: self.current.kind,
                held: self.own_replica.estimate().to_vec(),
            });
        }
        let boundary = self.boundary.as_ref().expect("just set");
        let start = carried_replica(
            boundary.kind,
            &boundary.held,
            self.t == self.started_at,
            next.kind,
            self.m,
        );
        let target = Target {
            kind: next.kind,
            sigma: next.sigma,
            projection_std: next.projection_std,
        };
        self.own_replica = decoder_at(target, self.m, &start);
        self.encoder = Encoder::new(next.kind, self.m, next.sigma);
        self.encoder.set_replica(&start);
        for (n, &(weight, _)) in self.neighbours.iter_mut().zip(&next.neighbours) {
            n.weight = weight;
        }
        self.current = next;
        Ok(())
    }
}
