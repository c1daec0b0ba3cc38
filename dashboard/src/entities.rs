//! The rerun names of the dashboard (docs/contract.md, "The dashboard"), in one place so that the logger, the
//! blueprint, the tests and `check_rrd.py` agree on them. Node ids `k` are 1-based, as on the
//! wire.
//!
//! | entity | archetype | what |
//! |---|---|---|
//! | `network/msd_db` | `Scalars` | network MSD in dB at iteration `t` (see [`crate::network_msd`]) |
//! | `network/topology` | `GraphNodes` + `GraphEdges` | the scenario's graph, nodes `1..=N` coloured by their MSD |
//! | `nodes/<k>/msd_db` | `Scalars` | node `k`'s MSD in dB, `10 log10 ‖w_o − w_k‖²` |
//! | `nodes/<k>/estimate` | `Scalars` (m instances) | node `k`'s estimate `w_k`, one series per coefficient `w[1]..w[m]` |
//! | `nodes/<k>/payload_bits` | `Scalars` | payload bits per node-iteration: Δ`payload_bits_sent` / Δ`seq` |
//! | `nodes/<k>/updates_dropped` | `Scalars` | cumulative updates lost (telemetry counter) |
//! | `nodes/<k>/updates_rejected` | `Scalars` | cumulative updates refused by the decoder |
//! | `nodes/<k>/resyncs` | `Scalars` | cumulative resyncs |
//! | `nodes/<k>/excluded` | `TextLog` | whenever it changes, the neighbours node `k`'s resilient combination leaves out (`leaves out node 3`, `leaves out no neighbour`) |
//! | `network/msd_spread/<q>` | `Scalars` | the spread of the live nodes' latest MSD in dB, `q` = `p10`, `median`, `p90`, `worst` (see [`SPREAD`]), with the topology colours |
//! | `network/worst` | `TextLog` | the worst few nodes by name and MSD (`worst: node 37 -12.1 dB, ...`), when that set changes (at most every 5 s) |
//! | `network/estimate_mean` | `Scalars` (m instances) | the mean of the live nodes' latest estimates, with the topology colours |
//! | `events/config` | `TextLog` | one entry per configuration version: `version v: scheme …, mu …` |
//! | `events/nodes` | `TextLog` | a node's first report; a node left, came back, restarted, or switched configuration version |
//! | `diagnostics/decimated` | `Scalars` | cumulative telemetry reports not logged per node (see [`crate::Policy`]) |
//! | `diagnostics/malformed` | `Scalars` | cumulative telemetry messages refused |
//!
//! Timelines: [`ITERATION`] (sequence: the node's `seq` for per-node entities, `t` for
//! `network/msd_db`, the network iteration reached for the graph, the events and the
//! diagnostics) and [`WALL_TIME`] (timestamp: when the dashboard logged the row). Rerun's own
//! `log_time` is turned off: it would duplicate `wall_time`.

use rerun::EntityPath;

/// The sequence timeline: iterations (1-based, as `seq` on the wire).
pub const ITERATION: &str = "iteration";
/// The timestamp timeline: the dashboard's clock when it logged the row.
pub const WALL_TIME: &str = "wall_time";

/// The rerun application id of every dashboard recording.
pub const APPLICATION_ID: &str = "diffusion-net";

pub const NETWORK_MSD_DB: &str = "network/msd_db";
pub const NETWORK_TOPOLOGY: &str = "network/topology";
pub const NETWORK_WORST: &str = "network/worst";
pub const NETWORK_ESTIMATE_MEAN: &str = "network/estimate_mean";
pub const EVENTS_CONFIG: &str = "events/config";
pub const EVENTS_NODES: &str = "events/nodes";
pub const DIAGNOSTICS_DECIMATED: &str = "diagnostics/decimated";
pub const DIAGNOSTICS_MALFORMED: &str = "diagnostics/malformed";

/// The series of `network/msd_spread/<q>`: `(q, quantile, legend, colour)`; `worst` is the
/// maximum. Blue to red, as the topology's colours go from good to bad.
pub const SPREAD: [(&str, f64, &str, [u8; 3]); 4] = [
    ("p10", 0.1, "10th percentile", [60, 110, 220]),
    ("median", 0.5, "median", [40, 160, 80]),
    ("p90", 0.9, "90th percentile", [230, 150, 30]),
    ("worst", 1.0, "worst node", [210, 40, 40]),
];

/// `network/msd_spread/<q>`.
pub fn network_msd_spread(q: &str) -> String {
    format!("network/msd_spread/{q}")
}

/// From this many nodes on, the dashboard's layout shows the spread of the node MSD (and the
/// network's mean estimate) instead of one line per node: 100 overlapping lines read as none.
pub const LARGE_NETWORK: usize = 17;

/// `nodes/<k>/msd_db`.
pub fn node_msd_db(k: usize) -> String {
    format!("nodes/{k}/msd_db")
}
/// `nodes/<k>/estimate`.
pub fn node_estimate(k: usize) -> String {
    format!("nodes/{k}/estimate")
}
/// `nodes/<k>/payload_bits`.
pub fn node_payload_bits(k: usize) -> String {
    format!("nodes/{k}/payload_bits")
}
/// `nodes/<k>/updates_dropped`.
pub fn node_updates_dropped(k: usize) -> String {
    format!("nodes/{k}/updates_dropped")
}
/// `nodes/<k>/updates_rejected`.
pub fn node_updates_rejected(k: usize) -> String {
    format!("nodes/{k}/updates_rejected")
}
/// `nodes/<k>/resyncs`.
pub fn node_resyncs(k: usize) -> String {
    format!("nodes/{k}/resyncs")
}

/// `nodes/<k>/excluded`.
pub fn node_excluded(k: usize) -> String {
    format!("nodes/{k}/excluded")
}

/// The per-node paths of node `k`, built once (an [`EntityPath`] clone is a reference count).
#[derive(Debug, Clone)]
pub(crate) struct NodePaths {
    pub msd_db: EntityPath,
    pub estimate: EntityPath,
    pub payload_bits: EntityPath,
    pub updates_dropped: EntityPath,
    pub updates_rejected: EntityPath,
    pub resyncs: EntityPath,
    pub excluded: EntityPath,
}

impl NodePaths {
    pub fn new(k: usize) -> Self {
        Self {
            msd_db: EntityPath::from(node_msd_db(k)),
            estimate: EntityPath::from(node_estimate(k)),
            payload_bits: EntityPath::from(node_payload_bits(k)),
            updates_dropped: EntityPath::from(node_updates_dropped(k)),
            updates_rejected: EntityPath::from(node_updates_rejected(k)),
            resyncs: EntityPath::from(node_resyncs(k)),
            excluded: EntityPath::from(node_excluded(k)),
        }
    }
}

/// MSD in dB; values at or below zero are floored at -300 dB (a node that knows `w_o` exactly).
pub fn db(msd: f64) -> f64 {
    diffusion_estimator::sim::db(msd.max(1e-30))
}
