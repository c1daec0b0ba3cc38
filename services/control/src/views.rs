//! Response bodies: what `GET` shows of the current version (sorted, ids 1-based).

use serde::Serialize;
use utoipa::ToSchema;

use crate::config::{Combination, ResilienceBody, SchemeBody, Versioned};
use crate::nodes::{ApplyOutcome, NodeLive};
use crate::validate::ValidConfig;

/// `GET /v1/network`.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct NetworkView {
    /// The configuration version (also the `ETag`).
    pub version: u64,
    /// Number of nodes `N` (ids 1..=N).
    pub nodes: usize,
    /// Dimension `m` of the estimated vector.
    pub dimension: usize,
    pub scheme: SchemeBody,
    /// Information bits a node sends per iteration under this scheme.
    pub payload_bits_per_node_iteration: u64,
    /// `mu_k`, node 1 first.
    pub mu: Vec<f64>,
    /// `sigma_k`, node 1 first.
    pub sigma: Vec<f64>,
    pub projection_std: f64,
    /// The rule (or links, or matrix) as it was given.
    pub combination: Combination,
    /// The resulting weights on the graph's links (`{"rule": "links", ...}`, as a PATCH takes
    /// them); the dense matrix is `GET /v1/network/matrix`.
    pub weights: Combination,
    /// Telemetry reports per second per node.
    pub telemetry_hz: f64,
    /// The resilient combination (`exclude` 0: off).
    pub resilience: ResilienceBody,
    /// The revoked identities, sorted (empty: none).
    pub revoked: Vec<String>,
}

impl NetworkView {
    pub fn of(v: &Versioned<ValidConfig>) -> Self {
        let c = &v.config;
        Self {
            version: v.version,
            nodes: c.nodes(),
            dimension: c.dimension(),
            scheme: SchemeBody::of(c.scheme()),
            payload_bits_per_node_iteration: c.payload_bits_per_node_iteration(),
            mu: c.mu().to_vec(),
            sigma: c.sigma().to_vec(),
            projection_std: c.projection_std(),
            combination: c.config().combination.clone(),
            weights: Combination::links_of(c.weights(), &c.base().topology),
            telemetry_hz: c.telemetry_hz(),
            resilience: ResilienceBody::of(c.config().resilience),
            revoked: c.config().revoked.iter().cloned().collect(),
        }
    }
}

/// A neighbour's weight in a node's combination.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct NeighbourWeight {
    pub id: usize,
    pub weight: f64,
}

/// `GET /v1/nodes/{k}`.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct NodeView {
    pub id: usize,
    /// The network's configuration version.
    pub version: u64,
    /// The network-wide scheme.
    pub scheme: SchemeBody,
    pub mu: f64,
    pub sigma: f64,
    /// `lambda_kk`.
    pub self_weight: f64,
    /// Every graph neighbour with the weight node k gives it (possibly 0), by id.
    pub neighbours: Vec<NeighbourWeight>,
    /// Its identity `node-<k>` is revoked: the other nodes drop what it sends, the routers
    /// refuse its certificate, and its telemetry is not shown (`live` is absent).
    pub revoked: bool,
    /// The node's live state, when it has been heard of.
    pub live: Option<NodeLive>,
}

impl NodeView {
    pub fn of(v: &Versioned<ValidConfig>, index: usize, live: Option<NodeLive>) -> Self {
        let c = &v.config;
        let w = c.weights().matrix();
        let topology = &c.base().topology;
        let revoked = c.config().revoked.contains(&format!("node-{}", index + 1));
        Self {
            id: index + 1,
            version: v.version,
            scheme: SchemeBody::of(c.scheme()),
            mu: c.mu()[index],
            sigma: c.sigma()[index],
            self_weight: w[(index, index)],
            neighbours: topology
                .neighbours(index)
                .iter()
                .map(|&k| NeighbourWeight {
                    id: k + 1,
                    weight: w[(index, k)],
                })
                .collect(),
            revoked,
            live: if revoked { None } else { live },
        }
    }
}

/// The answer to an accepted change that every live node applied.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct ChangeView {
    pub version: u64,
    /// Which nodes applied it, and which were down (not waited for).
    pub outcome: ApplyOutcome,
    pub network: NetworkView,
}

/// `GET /v1/analysis`: the mean-stability analysis of the current config (paper §IV), as
/// `diffusion analyze` computes it.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct AnalysisView {
    pub version: u64,
    pub scheme: SchemeBody,
    /// Whether every reported spectral radius is below 1 (always true for an accepted config).
    pub mean_stable: bool,
    /// Spectral radius of the paper's block matrix.
    pub spectral_radius: f64,
    /// `rho(diag(1 - mu_k r_u) Lambda)`.
    pub adaptation_spectral_radius: f64,
    /// `rho(I - S H)` where the paper's analysis covers the scheme.
    pub reconstruction_spectral_radius: Option<f64>,
    /// `max_k |1 - sigma_k|` (reduced-dim).
    pub reconstruction_step_factor: Option<f64>,
    /// Theoretical steady-state network MSD in dB (Gaussian regressors; full and
    /// no-cooperation only; absent if mean-square unstable).
    pub theory_steady_state_msd_db: Option<f64>,
    /// The same from the second-order recursion.
    pub theory_steady_state_msd_db_second_order: Option<f64>,
    pub note: Option<String>,
}

impl AnalysisView {
    pub fn of(v: &Versioned<ValidConfig>) -> Self {
        let a = v.config.analysis();
        Self {
            version: v.version,
            scheme: SchemeBody::of(v.config.scheme()),
            mean_stable: a.mean_stable,
            spectral_radius: a.spectral_radius,
            adaptation_spectral_radius: a.adaptation_spectral_radius,
            reconstruction_spectral_radius: a.reconstruction_spectral_radius,
            reconstruction_step_factor: a.reconstruction_step_factor,
            theory_steady_state_msd_db: a.theory_steady_state_msd_db,
            theory_steady_state_msd_db_second_order: a.theory_steady_state_msd_db_second_order,
            note: a.note.map(str::to_string),
        }
    }
}

/// `GET /healthz`.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct HealthView {
    /// `ok`; `degraded` when a live node reports what the service cannot trust (a version
    /// it never issued, a diverged or non-finite estimate); `no-router` (HTTP 503) while the
    /// service has no zenoh router link. `problems` says what.
    pub status: String,
    /// One line per problem, naming the node (absent when there is none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub problems: Vec<String>,
    pub version: u64,
    pub nodes: usize,
    /// Nodes currently up.
    pub nodes_alive: usize,
}
