//! The pure part of the dashboard: decoded telemetry, configuration and liveliness events in,
//! rerun log calls out.
//!
//! [`Logger`] knows nothing of zenoh, threads or clocks: the caller hands it each message with
//! the wall-clock time to log it at, so the tests drive it with synthetic messages into an
//! in-memory recording and inspect exactly what was logged. The [`Dashboard`](crate::Dashboard)
//! drives it from its logging thread.
//!
//! What it logs (entity paths in [`crate::entities`]):
//! - per report that is not thinned ([`Policy::node_every`]): `nodes/<k>/msd_db` at every
//!   iteration its MSD trace covers (a node reports a few times per second, with the MSD of
//!   each iteration since its previous report; thinned to every `node_every`-th) and
//!   `nodes/<k>/estimate` (m scalars) at `iteration = seq`;
//! - `nodes/<k>/payload_bits`, `…/updates_dropped`, `…/updates_rejected`, `…/resyncs`: step
//!   series (`StepAfter`), logged on the node's first report, whenever the value changes, and
//!   at least every [`Policy::topology_every`] of its iterations so the line reaches the
//!   present. Payload bits per node-iteration is `Δpayload_bits_sent / Δseq` since the
//!   previous logged report, so `full` (m = 6: 384 bits) switching to `single-bit-sign` shows
//!   as 384 → 1 at the switch;
//! - `network/msd_db` at every iteration [`NetworkMsd`] settles;
//! - `network/topology`: the graph once (edges static), node colours again when the network
//!   advanced [`Policy::topology_every`] iterations and [`Policy::topology_period`] passed;
//!   with them, the spread of the node MSD, the worst few nodes and the mean estimate
//!   (`network/msd_spread/*`, `network/worst`, `network/estimate_mean`);
//! - `events/config`: one entry per configuration version (a republished version is ignored),
//!   at the network iteration reached; `events/nodes`: first reports, departures, restarts, version
//!   switches;
//! - `diagnostics/decimated` and `diagnostics/malformed` when [`Logger::log_diagnostics`] is
//!   called and they changed.
//!
//! Input is never trusted: a report with a sender outside `1..=N`, iteration 0, an estimate
//! that is not `m` finite values, or a non-finite or negative MSD is refused and counted, never
//! a panic. A failed rerun log call is counted and warned about once.

// The types are here; their `impl Logger` blocks are split by what they log.
mod diagnostics;
mod events;
mod lifecycle;
mod network;
mod spread;
mod telemetry;

use std::collections::BTreeSet;

use rerun::{EntityPath, RecordingStream};

use crate::entities::NodePaths;
use crate::network_msd::NetworkMsd;
use crate::policy::Policy;

/// What became of one telemetry report.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Its per-node series were logged.
    Logged,
    /// Counted for `network/msd_db`, but its per-node series were thinned out
    /// ([`Policy::node_every`]): decimated.
    Thinned,
    /// The same iteration of that node again (a free-running node re-reports its last
    /// iteration when it stops): not logged again, counted as repeated.
    Repeated,
    /// Refused (see [`Refusal`]).
    Refused(Refusal),
}

/// Why a report was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// The sender is not a node of the scenario (`1..=N`).
    Sender,
    /// Iteration 0 (iterations are 1-based).
    SeqZero,
    /// The estimate does not have the scenario's `m` values.
    Dimension,
    /// A NaN or infinite estimate value, or an MSD that is not a finite non-negative number.
    NotFinite,
    /// An MSD trace that does not check ([`diffusion_proto::telemetry::msd_series`]): too
    /// long, not ending at the report's iteration, or beyond the dB range.
    Trace,
    /// The node's identity is revoked (the newest configuration's `revoked`).
    Revoked,
}

/// What the logger did so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LoggerStats {
    /// Reports handed to [`Logger::telemetry`].
    pub reports: u64,
    /// Reports whose per-node series were logged.
    pub logged: u64,
    /// Reports thinned out ([`Outcome::Thinned`]).
    pub thinned: u64,
    /// Repeated iterations ([`Outcome::Repeated`]).
    pub repeated: u64,
    /// Reports refused ([`Outcome::Refused`]).
    pub refused: u64,
    /// Values logged to `network/msd_db`.
    pub network_points: u64,
    /// The last iteration logged to `network/msd_db`.
    pub last_iteration: Option<u64>,
    /// Configuration versions logged to `events/config`.
    pub config_versions: u64,
    /// Configuration messages of a version already logged (republications).
    pub config_repeats: u64,
    /// Rerun log calls that failed.
    pub log_errors: u64,
}

#[derive(Debug)]
struct NodeState {
    paths: NodePaths,
    last_seq: Option<u64>,
    /// `(seq, payload_bits_sent)` of the last report whose per-node series were logged.
    last_logged: Option<(u64, u64)>,
    /// When they were logged (wall seconds).
    logged_wall: f64,
    /// The step series (payload bits, dropped, rejected, resyncs) as last logged, and when.
    steps: Option<(u64, [f64; 4])>,
    msd_db: Option<f64>,
    /// Its latest estimate (for `network/estimate_mean`).
    estimate: Vec<f64>,
    config_version: Option<u64>,
    left: bool,
    /// The neighbours its last report said it leaves out (node ids), as last logged.
    excluded: Vec<u32>,
}

/// Turns decoded messages into rerun log calls (see the module docs).
pub struct Logger {
    rec: RecordingStream,
    policy: Policy,
    dimension: usize,
    nodes: Vec<NodeState>,
    network: NetworkMsd,
    network_path: EntityPath,
    versions: BTreeSet<u64>,
    /// The revoked identities of the newest configuration version logged.
    revoked: BTreeSet<String>,
    node_ids: Vec<String>,
    positions: Vec<[f32; 2]>,
    /// `(iteration, wall secs)` of the last topology colours; whether they changed since.
    topology_logged: (u64, f64),
    topology_dirty: bool,
    /// `network/msd_spread/<q>` of each [`SPREAD`](crate::entities::SPREAD) entry.
    spread_paths: Vec<EntityPath>,
    /// The nodes `network/worst` named last (sorted ids), and when.
    worst_logged: (Vec<usize>, f64),
    /// Decimated and malformed before the logger (the inbox), set by the caller.
    upstream: (u64, u64),
    diagnostics_logged: Option<(u64, u64)>,
    stats: LoggerStats,
    warned_log_error: bool,
}
