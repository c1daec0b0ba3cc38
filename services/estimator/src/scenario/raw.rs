//! The raw serde types a scenario file parses into, before any check: the file format itself,
//! apart from what its values must satisfy. The forms a file shares with the control API (the
//! combination, per-node values, resilience) are the estimator's own types.

use serde::Deserialize;

use crate::per_node::PerNode;
use crate::resilience::ResilienceBody;
use crate::scheme::SchemeLevel;
use crate::weights::Combination;

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawScenario {
    pub(super) name: Option<String>,
    pub(super) iterations: Option<u64>,
    pub(super) trials: Option<u64>,
    pub(super) seed: Option<u64>,
    pub(super) topology: RawTopology,
    pub(super) combination: Combination,
    #[serde(default)]
    pub(super) data: RawData,
    pub(super) scheme: Vec<RawScheme>,
    pub(super) attack: Option<RawAttack>,
}

/// `[attack]`: the compromised nodes of a red-team run.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawAttack {
    pub(super) nodes: Vec<usize>,
    pub(super) model: String,
    pub(super) start: Option<u64>,
    pub(super) strength: Option<f64>,
    pub(super) target: Option<Vec<f64>>,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub(super) enum RawTopology {
    /// The paper's 7-node graph. (Empty struct variants, not unit variants: serde ignores
    /// unknown fields next to the tag of a unit variant.)
    Paper {},
    Edges {
        nodes: usize,
        edges: Vec<[usize; 2]>,
    },
    Ring {
        nodes: usize,
    },
    Grid {
        rows: usize,
        cols: usize,
    },
    RandomGeometric {
        nodes: usize,
        radius: f64,
        #[serde(default)]
        seed: u64,
    },
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(super) struct RawData {
    pub(super) dimension: usize,
    pub(super) regressor_variance: f64,
    pub(super) noise_scale: f64,
    pub(super) beta: RawDraw,
    pub(super) target: RawDraw,
    pub(super) drift: f64,
}

impl Default for RawData {
    fn default() -> Self {
        Self {
            dimension: 6,
            regressor_variance: 0.1,
            noise_scale: 0.1,
            beta: RawDraw::Named("uniform".into()),
            target: RawDraw::Named("gaussian".into()),
            drift: 0.0,
        }
    }
}

/// A named distribution (`"uniform"`, `"gaussian"`) or fixed values.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub(super) enum RawDraw {
    Named(String),
    Values(Vec<f64>),
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawScheme {
    pub(super) name: String,
    pub(super) label: Option<String>,
    pub(super) r: Option<usize>,
    pub(super) bits: Option<usize>,
    pub(super) coords: Option<usize>,
    pub(super) batch: Option<usize>,
    pub(super) mu: PerNode,
    pub(super) sigma: Option<PerNode>,
    pub(super) projection_std: Option<f64>,
    pub(super) resilience: Option<ResilienceBody>,
}

impl RawScheme {
    /// The scheme's level as [`parse_level`](crate::scheme::SchemeKind::parse_level) takes
    /// it: one parse path for the file, the API and the wire.
    pub(super) fn level(&self) -> SchemeLevel {
        SchemeLevel {
            r: self.r,
            bits: self.bits,
            coords: self.coords,
            batch: self.batch,
        }
    }
}
