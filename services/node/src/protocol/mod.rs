//! The node's protocol beside the estimation core, with no I/O: which received updates are
//! applied, held or refused, when a neighbour counts as live, which configuration version runs,
//! when an update carries a keyframe, what a lockstep round waits for.
//!
//! Why a layer of its own: these rules decide what the network computes, so they are tested as
//! plain functions ([`tests`]), without zenoh, tokio or a clock. The async shell
//! ([`crate::shell`]) turns events (bytes on a key, a liveliness change, a tick) into calls here,
//! and what comes back (bytes to publish, a snapshot to record, an acknowledgement to send,
//! [`Notice`]s to log) into publications and log lines. Time comes in as a [`Duration`] since
//! the node started, read by the shell.
//!
//! - [`inbound`]: an update from the bytes on a neighbour's key to the core, held while its
//!   replica waits for a resync;
//! - [`presence`]: liveliness, restarts and freshness of the neighbours; back-pressure;
//! - [`configs`]: configuration versions from the control service and the switch to them;
//! - [`round`]: what one lockstep round waits for;
//! - [`warm`]: a restarted node's first estimate, from its neighbours' snapshots;
//! - here: the state, the keyframe cadence of our own updates, the counters.

mod configs;
mod inbound;
mod notice;
mod presence;
mod round;
#[cfg(test)]
mod tests;
mod warm;

use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;
use std::time::Duration;

use diffusion_estimator::Scenario;
use diffusion_estimator::node::NodeCore;
use diffusion_estimator::scheme::Payload;
use diffusion_proto::WireUpdate;

pub(crate) use notice::Notice;
pub(crate) use presence::Signals;
pub(crate) use round::Round;

/// What the protocol knows of one neighbour (by slot, the order of [`Protocol::neighbours`]).
#[derive(Debug)]
struct Peer {
    /// 0-based index.
    k: usize,
    /// Arrivals of its liveliness token seen so far.
    seen_arrivals: u64,
    /// When we last heard from it (an update; for a batched neighbour, which publishes
    /// updates only at its batch ends, its telemetry too).
    last_heard: Duration,
    /// Its telemetry messages seen so far.
    seen_reports: u64,
    /// Updates held while its replica waits for a resync, or for a configuration version
    /// unknown here (bounded: [`inbound::PENDING`]).
    pending: BTreeMap<u64, WireUpdate>,
    /// Lockstep: updates that arrived ahead of their round (bounded: [`round::EARLY`]).
    early: BTreeMap<u64, WireUpdate>,
    /// It restarted and has sent nothing since (it joins a lockstep network at the round the
    /// network is at, so its past updates are not waited for).
    joining: bool,
}

/// What the node counts of its input and output besides the core's counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct Counts {
    /// Configuration messages refused (malformed, not fitting this node, unstable).
    pub bad_configs: u64,
    /// Update messages that did not decode (counted as rejected in telemetry).
    pub malformed: u64,
    /// Updates whose `sender` is not the node of the key they arrived on, or that carry more
    /// values than this network's schemes ever send (counted as rejected in telemetry).
    pub forged: u64,
    /// Observations the core refused (wrong dimension, not finite).
    pub bad_samples: u64,
    /// Update messages published, keyframes included, in bytes.
    pub encoded_bytes_sent: u64,
    /// Lockstep rounds that ended without a live neighbour's update or state.
    pub rounds_timed_out: u64,
    /// Update messages of a revoked neighbour, dropped unread (counted as rejected in
    /// telemetry).
    pub revoked: u64,
}

/// Our update `seq`, ready for the shell: the snapshot it records for resync queries and,
/// unless the scheme holds it (`batched-single-bit` between batches), the message to publish.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Outgoing {
    pub seq: u64,
    pub config_version: u64,
    /// The replica after the update (what a neighbour's replica of us holds).
    pub replica: Vec<f64>,
    /// The encoded [`WireUpdate`], or `None` when nothing goes on the wire.
    pub publish: Option<Vec<u8>>,
}

/// The node's protocol state: the core and everything the shell used to keep beside it.
pub(crate) struct Protocol {
    pub core: NodeCore,
    /// 1-based id.
    id: usize,
    peers: Vec<Peer>,
    /// The graph and data model, for checking configurations from the control service.
    scenario: Arc<Scenario>,
    /// A keyframe every this many updates published of a stateful scheme (0: never).
    keyframe_every: u64,
    /// The newest configuration version received and added to the core; the node switches to
    /// it at its next iteration boundary.
    wanted_version: u64,
    /// `(version, NetworkConfig bytes, telemetry rate)` of the versions received and not yet
    /// run (bounded: [`configs::RECEIVED_CONFIGS`]).
    received_configs: VecDeque<(u64, Vec<u8>, Option<f64>)>,
    /// The revoked nodes (0-based, increasing) of the wanted version, and of the version
    /// running ([`revoked`](Self::is_revoked)).
    wanted_revoked: Vec<usize>,
    revoked: Vec<usize>,
    /// The next update published carries a keyframe whatever the cadence (after a warm start).
    keyframe_next: bool,
    pub counts: Counts,
    /// What the shell should log, oldest first ([`Self::take_notices`]).
    notices: Vec<Notice>,
}

impl Protocol {
    /// The protocol of `core`, whose neighbours are `neighbours` (0-based, in slot order), at
    /// time zero.
    pub fn new(
        core: NodeCore,
        neighbours: &[usize],
        scenario: Arc<Scenario>,
        keyframe_every: u64,
    ) -> Self {
        Self {
            id: core.index() + 1,
            wanted_version: core.config_version(),
            core,
            peers: neighbours
                .iter()
                .map(|&k| Peer {
                    k,
                    seen_arrivals: 0,
                    last_heard: Duration::ZERO,
                    seen_reports: 0,
                    pending: BTreeMap::new(),
                    early: BTreeMap::new(),
                    joining: false,
                })
                .collect(),
            scenario,
            keyframe_every,
            received_configs: VecDeque::with_capacity(configs::RECEIVED_CONFIGS),
            wanted_revoked: Vec::new(),
            revoked: Vec::new(),
            keyframe_next: false,
            counts: Counts::default(),
            notices: Vec::new(),
        }
    }

    /// The neighbour (0-based) of slot `slot`.
    pub fn neighbour(&self, slot: usize) -> usize {
        self.peers[slot].k
    }

    /// How many neighbours (slots) there are.
    #[cfg(test)]
    pub fn slots(&self) -> usize {
        self.peers.len()
    }

    /// The slot of neighbour `k` (0-based), if it is one.
    pub fn slot(&self, k: usize) -> Option<usize> {
        self.peers.iter().position(|p| p.k == k)
    }

    /// What happened since the last call that the shell should log.
    pub fn take_notices(&mut self) -> Vec<Notice> {
        std::mem::take(&mut self.notices)
    }

    /// Our update `seq` with `payload` (the core's [`adapt_and_encode`] output): the snapshot
    /// to record and, unless held, the message. Every `keyframe_every`-th update published of
    /// a stateful scheme carries a keyframe (counted in updates, not iterations: a batched
    /// node's keyframes cost the same per message). `no-cooperation` sends an empty payload:
    /// a heartbeat that keeps lockstep rounds and runtime scheme switches uniform.
    ///
    /// [`adapt_and_encode`]: NodeCore::adapt_and_encode
    pub fn outgoing(&mut self, seq: u64, payload: Payload) -> Outgoing {
        let (s, replica) = self.core.snapshot();
        debug_assert_eq!(s, seq);
        let config_version = self.core.config_version();
        if payload.is_held() {
            return Outgoing {
                seq,
                config_version,
                replica,
                publish: None,
            };
        }
        // the core counted this update among those sent
        let published = self.core.counters().updates_sent;
        let every = self.keyframe_every;
        let due = std::mem::take(&mut self.keyframe_next)
            || (every > 0 && published.is_multiple_of(every));
        let keyframe = (due && self.core.stateful()).then(|| replica.clone());
        let bytes = WireUpdate {
            sender: self.id as u32,
            seq,
            config_version,
            payload,
            keyframe,
        }
        .encode_to_vec();
        self.counts.encoded_bytes_sent += bytes.len() as u64;
        Outgoing {
            seq,
            config_version,
            replica,
            publish: Some(bytes),
        }
    }

    /// The slots of the neighbours whose replica is behind (a resync is due); never a revoked
    /// one.
    pub fn behind(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.peers.len()).filter(|&s| {
            let k = self.peers[s].k;
            self.core.is_behind(k) && !self.is_revoked(k)
        })
    }

    /// Whether node `k` (0-based) is revoked by the configuration running.
    pub fn is_revoked(&self, k: usize) -> bool {
        self.revoked.binary_search(&k).is_ok()
    }
}
