//! `summary.json` of `diffusion simulate` as typed records (docs/contract.md): the file's shape is
//! written down here once, checked by the compiler, and read back by the table the command
//! prints. A figure that is not finite (a diverged curve) is written as `null`.

use std::collections::BTreeMap;

use serde::Serialize;

/// The whole file.
#[derive(Debug, Serialize)]
pub struct Summary {
    pub scenario: String,
    /// The scenario's `[attack]`, or `null`.
    pub attack: Option<AttackSummary>,
    pub nodes: usize,
    pub dimension: usize,
    pub iterations: u64,
    pub trials: u64,
    pub seed: u64,
    pub steady_state_window: &'static str,
    pub honest_nodes: &'static str,
    /// The first `full` scheme's steady state, the frontier's reference (`null`: none).
    pub full_steady_state_msd_db: Option<f64>,
    pub within_1db_of_full: &'static str,
    /// By scheme label.
    pub schemes: BTreeMap<String, SchemeSummary>,
}

impl Summary {
    pub const STEADY_STATE_WINDOW: &'static str =
        "mean of the linear MSD over the last 10% of iterations";
    pub const HONEST_NODES: &'static str = "honest_steady_state_msd_db averages the nodes outside attack.nodes (all nodes without an attack); under an attack, msd.csv, the plots and the frontier figures are the honest nodes'";
    pub const WITHIN_1DB_OF_FULL: &'static str = "first iteration whose MSD is at most full's steady state + 1 dB; bits: payload bits one node sent by then";
}

/// The attack a scenario runs (node ids 1-based).
#[derive(Debug, Serialize)]
pub struct AttackSummary {
    pub nodes: Vec<usize>,
    pub model: &'static str,
    pub start: u64,
    pub strength: f64,
    pub target: Option<Vec<f64>>,
}

/// One scheme's figures.
#[derive(Debug, Serialize)]
pub struct SchemeSummary {
    pub scheme: &'static str,
    pub payload_bits_per_node_iteration: u64,
    pub messages_per_node_iteration: f64,
    pub steady_state_msd_db: Option<f64>,
    pub honest_steady_state_msd_db: Option<f64>,
    pub final_msd_db: Option<f64>,
    pub iterations_to_within_1db_of_steady_state: Option<u64>,
    pub mean_stable: bool,
    pub spectral_radius: f64,
    /// Per node.
    pub mu: Vec<f64>,
    pub sigma: Vec<f64>,
    pub projection_std: f64,
    /// The scheme's compression level, where it has one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub r: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bits: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub coords: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub batch: Option<usize>,
    /// Present when the scenario has a `full` scheme.
    #[serde(flatten)]
    pub to_full: Option<ToFull>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub resilience: Option<ResilienceSummary>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub exclusions: Option<ExclusionsSummary>,
    /// Without an attack or resilience (the theory models every neighbour honest and kept).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub theory_steady_state_msd_db: Option<f64>,
}

/// How long and how many bits a scheme takes to come within 1 dB of `full`'s steady state
/// (`null`: it does not).
#[derive(Debug, Serialize)]
pub struct ToFull {
    pub iterations_to_within_1db_of_full: Option<u64>,
    pub payload_bits_to_within_1db_of_full: Option<u64>,
    pub iterations_relative_to_full: Option<f64>,
}

#[derive(Debug, Serialize)]
pub struct ResilienceSummary {
    pub exclude: usize,
    pub window: usize,
    pub margin: f64,
}

#[derive(Debug, Serialize)]
pub struct ExclusionsSummary {
    pub attacker_links_excluded: Option<f64>,
    pub honest_links_excluded: Option<f64>,
    pub attacker_links: u64,
    pub honest_links: u64,
}

/// `x` if it is finite (JSON has no NaN or infinity).
pub fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}
