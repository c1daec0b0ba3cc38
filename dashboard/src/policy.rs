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
//!    reached the logger) and once every [`Policy::node_period`] (zero by default; a large
//!    network's policy, [`Policy::for_nodes`], sets it, and logs one MSD point per report
//!    instead of its whole trace: [`Policy::node_trace`]). A thinned report still counts for `network/msd_db` and is also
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
    /// ...and at most once every this long (zero: every report that reached the logger).
    pub node_period: Duration,
    /// Log the MSD of every iteration a report's trace covers to `nodes/<k>/msd_db` (true), or
    /// only the report's own (false: one point per report).
    pub node_trace: bool,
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
            node_period: Duration::ZERO,
            node_trace: true,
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
    /// The policy of a live viewer of a network of `nodes` nodes: [`Policy::default`] below
    /// [`LARGE_NETWORK`](crate::entities::LARGE_NETWORK) nodes; from there on, each node's
    /// per-node series once every `nodes / 50` seconds (2 s at 100 nodes), one point per
    /// report, so that the viewer takes in about as much as from 7 nodes. The layout of a large
    /// network shows the spread and the mean, which come from every report; the network MSD
    /// still gets one value per iteration. A recording to a file keeps every point
    /// ([`DashboardSpec::new`](crate::DashboardSpec::new)).
    ///
    /// Why: rerun's web viewer takes in received data for about 10 ms per frame, so a viewer
    /// drawing a few frames per second (software rendering: 4.6 fps in headless Chromium on 2
    /// cores) falls behind 200 reports/s of 100 nodes, seconds and growing
    /// (docs/benchmarks.md, "The dashboard at 100 nodes").
    pub fn for_nodes(nodes: usize) -> Self {
        let default = Self::default();
        if nodes < crate::entities::LARGE_NETWORK {
            return default;
        }
        Self {
            node_period: Duration::from_secs_f64(nodes as f64 / 50.0),
            node_trace: false,
            ..default
        }
    }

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
