//! How the dashboard keeps up with the network, and what it gives up when it cannot.
//!
//! Nodes publish telemetry at the network's telemetry rate (2 reports/s per node by default,
//! at most 1000), each report carrying the MSD of every iteration since the previous one; a
//! node iterating at 1000 Hz thus hands the logger 1000 MSD points per second in a few
//! messages. The path is zenoh callback → bounded queue → one logging thread (see
//! [`crate::inbox`]). The policy, in order:
//!
//! 1. **Queue overflow coalesces per node.** The queue holds [`Policy::queue_capacity`]
//!    reports. When it is full, a node's newest report waits in a one-report slot of its own
//!    instead; a newer report of that node replaces it, and the replaced report is
//!    *decimated*. The logger takes the queue and the slots together, so each node's reports
//!    still arrive in order, and the newest state of every node always gets through: under
//!    overload the dashboard shows fewer points, never stale ones. Configuration and
//!    liveliness events have their own queue and are never coalesced.
//! 2. **Per-node series may be thinned.** A node's per-node entities are logged at most once
//!    every [`Policy::node_every`] of its iterations (1, the default: every report that
//!    reached the logger). A thinned report still counts for `network/msd_db` and is also
//!    *decimated* (it was not logged per node). `payload_bits` is always the average over the
//!    interval since the previous logged point, so thinning does not bias it.
//! 3. **`network/msd_db` gets one value per iteration it logs**, whatever 1. and 2. did: a node
//!    whose report of iteration `t` was decimated counts with its latest report before `t`
//!    (see [`crate::network_msd`]).
//!
//! Nothing is dropped silently: every telemetry message received is either *malformed*
//! (refused), *logged* (per-node series written), *decimated*, or *repeated* (an iteration of
//! that node already logged: a free-running node re-reports its last one when it stops), and
//! `received = malformed + logged + decimated + repeated` once the dashboard has finished
//! ([`crate::DashboardStats`]). The decimated count is logged to `diagnostics/decimated` and
//! `tracing::warn!`ed the first time it becomes non-zero, and again with the total at the end.

use std::time::Duration;

/// The keeping-up knobs; [`Policy::default`] suits the paper network at 1000 Hz per node.
#[derive(Debug, Clone, PartialEq)]
pub struct Policy {
    /// Telemetry reports waiting for the logger (≥ 1); beyond it, only the newest report per
    /// node waits. 4096 is ~0.6 s of the paper network at full rate.
    pub queue_capacity: usize,
    /// Log a node's per-node series at most once every this many of its iterations (≥ 1).
    pub node_every: u64,
    /// Re-log the topology colours whenever the network iteration advanced by this many...
    pub topology_every: u64,
    /// ...or this long passed since the last time and the colours changed.
    pub topology_period: Duration,
    /// A node silent this long (or whose liveliness token went away) leaves the network MSD
    /// until it reports again.
    pub stale_after: Duration,
    /// How long `network/msd_db` waits for a first report of every scenario node before it
    /// starts with the nodes that did report.
    pub join_grace: Duration,
    /// A node more than this many iterations behind the most advanced live node no longer holds
    /// `network/msd_db` back (it counts with its latest report, like a restarted node).
    pub max_lag: u64,
    /// The topology colour scale, MSD in dB: `(best, worst)`, e.g. `(-60.0, 0.0)`; blue at
    /// `best`, red at `worst`.
    pub colour_range_db: (f64, f64),
}

impl Default for Policy {
    fn default() -> Self {
        Self {
            queue_capacity: 4096,
            node_every: 1,
            topology_every: 100,
            topology_period: Duration::from_millis(500),
            stale_after: Duration::from_secs(2),
            join_grace: Duration::from_secs(2),
            max_lag: 10_000,
            colour_range_db: (-60.0, 0.0),
        }
    }
}

impl Policy {
    /// The same policy with every count at least 1 and a usable colour range, so that the
    /// logger never divides by zero or loops on a zero period.
    pub(crate) fn sanitized(&self) -> Self {
        let (best, worst) = self.colour_range_db;
        let colour_range_db = if best.is_finite() && worst.is_finite() && best != worst {
            (best, worst)
        } else {
            Self::default().colour_range_db
        };
        Self {
            queue_capacity: self.queue_capacity.max(1),
            node_every: self.node_every.max(1),
            topology_every: self.topology_every.max(1),
            max_lag: self.max_lag.max(1),
            colour_range_db,
            ..self.clone()
        }
    }
}
