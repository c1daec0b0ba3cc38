//! What a node reports in its telemetry: [`NodeCounters`].
//!
//! Separate because every part of the node adds to it (sending, receiving, resync, the
//! resilient combination) and the shell reads it as a whole; it is plain data.

/// Counters a node reports in its telemetry.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NodeCounters {
    pub payload_bits_sent: u64,
    /// Updates that go on the wire: one per iteration, except that `batched-single-bit` holds
    /// its bits between batches ([`Payload::is_held`](crate::scheme::Payload::is_held)).
    pub updates_sent: u64,
    pub updates_received: u64,
    pub updates_dropped: u64,
    pub updates_rejected: u64,
    pub resyncs: u64,
    /// Updates and snapshots refused as implausible
    /// ([`InputLimits`](crate::limits::InputLimits)): also counted in `updates_rejected`.
    pub implausible: u64,
    /// Replicas that started over after [`RECOVER_AFTER`](crate::limits::RECOVER_AFTER)
    /// refusals in a row.
    pub recoveries: u64,
    /// Replicas replaced by a keyframe that differed from them
    /// ([`Delivered::Repaired`](super::Delivered::Repaired)).
    pub repairs: u64,
    /// Neighbours left out of a combination by the resilient combination, summed over
    /// iterations (one per neighbour and iteration).
    pub exclusions: u64,
}
