//! What a node holds of each neighbour: [`Neighbour`] (its replica, the replica's version and
//! sequence number, liveness, whether it waits for a resync) with the queries and liveness
//! changes on it, and the continuity rule by which a replica changes scheme ([`Target`],
//! [`carried_replica`], [`decoder_at`]).
//!
//! Separate from receiving and resyncing, which change replicas by the rules of the wire: this
//! is the per-neighbour state itself, and the continuity rule that both a sender switching its
//! own replica ([`version`](super::version)) and every receiver apply, so they stay identical.

use super::NodeCore;
use crate::scheme::{Decoder, SchemeKind, dot};

/// What a replica switches to: a version's scheme with its sender's `sigma` and the std.
#[derive(Debug, Clone, Copy)]
pub(super) struct Target {
    pub(super) kind: SchemeKind,
    pub(super) sigma: f64,
    pub(super) projection_std: f64,
}

/// The continuity rule (module docs): where a replica of kind `old` holding `held` starts
/// under kind `new`; `fresh`: no update sent (applied) yet.
pub(super) fn carried_replica(
    old: SchemeKind,
    held: &[f64],
    fresh: bool,
    new: SchemeKind,
    m: usize,
) -> Vec<f64> {
    if fresh || held.len() != m {
        return new.initial_replica(m);
    }
    if new == old || new != SchemeKind::SingleBitProjection {
        return held.to_vec();
    }
    let norm = dot(held, held).sqrt();
    if norm.is_finite() && norm > 1e-300 {
        let inv = 1.0 / norm;
        held.iter().map(|x| x * inv).collect()
    } else {
        new.initial_replica(m)
    }
}

/// A fresh decoder of `target` starting from `start`.
pub(super) fn decoder_at(target: Target, m: usize, start: &[f64]) -> Decoder {
    let mut d = Decoder::new(target.kind, m, target.sigma);
    d.set_estimate(start);
    d
}

/// What a node knows of one neighbour.
#[derive(Debug, Clone)]
pub(super) struct Neighbour {
    /// 0-based index.
    pub(super) index: usize,
    /// `lambda_ik` under the node's own current version (0: not combined).
    pub(super) weight: f64,
    pub(super) replica: Decoder,
    /// The configuration version of the replica (of the last update or snapshot applied).
    pub(super) version: u64,
    /// The projection std of that version.
    pub(super) projection_std: f64,
    /// After a rejoin: the next update or snapshot may be of any known version.
    pub(super) any_version: bool,
    /// Sequence number of the last update applied (0: none yet).
    pub(super) applied: u64,
    pub(super) live: bool,
    pub(super) needs_resync: bool,
    /// Updates and snapshots refused in a row as stale or implausible
    /// ([`RECOVER_AFTER`](crate::limits::RECOVER_AFTER)).
    pub(super) refused_run: u32,
}

impl NodeCore {
    /// The seq of the last update (or snapshot) applied to neighbour `from`'s replica.
    pub fn applied(&self, from: usize) -> Option<u64> {
        self.neighbour(from).map(|n| n.applied)
    }

    /// What this node holds of neighbour `from`'s `phi` (its replica `a_k`).
    pub fn replica(&self, from: usize) -> Option<&[f64]> {
        self.neighbour(from).map(|n| n.replica.estimate())
    }

    /// The whole state of the replica of neighbour `from` (`a_k`, and the adaptive schemes'
    /// steps and last bits), for inspection: after update [`applied`](Self::applied) it must
    /// equal the sender's [`snapshot`](Self::snapshot) at that seq, unless
    /// [`is_behind`](Self::is_behind).
    pub fn replica_state(&self, from: usize) -> Option<Vec<f64>> {
        self.neighbour(from).map(|n| n.replica.state())
    }

    /// The configuration version of neighbour `from`'s replica (of the last update or snapshot
    /// applied to it).
    pub fn replica_version(&self, from: usize) -> Option<u64> {
        self.neighbour(from).map(|n| n.version)
    }

    /// Whether the replica of neighbour `from` waits for a resync.
    pub fn is_behind(&self, from: usize) -> bool {
        self.neighbour(from).is_some_and(|n| n.needs_resync)
    }

    /// Neighbours (0-based) whose replica waits for a resync.
    pub fn needs_resync(&self) -> impl Iterator<Item = usize> + '_ {
        self.neighbours
            .iter()
            .filter(|n| n.needs_resync)
            .map(|n| n.index)
    }

    pub(super) fn neighbour(&self, from: usize) -> Option<&Neighbour> {
        self.neighbours.iter().find(|n| n.index == from)
    }

    pub(super) fn slot(&self, from: usize) -> Option<usize> {
        self.neighbours.iter().position(|n| n.index == from)
    }

    /// Marks neighbour `from` as down (its weight is spread over the live ones) or back up.
    pub fn set_live(&mut self, from: usize, live: bool) {
        if let Some(n) = self.neighbours.iter_mut().find(|n| n.index == from) {
            n.live = live;
        }
    }

    /// Whether an update of neighbour `from` is due at its iteration `t`, as far as this node
    /// knows (the scheme of its replica: a batched neighbour sends only at its batch ends).
    /// A lockstep round waits for the ones that are due.
    pub fn expects_update(&self, from: usize, t: u64) -> bool {
        self.neighbour(from)
            .is_some_and(|n| n.replica.kind().sends_at(t))
    }

    /// The scheme of this node's replica of neighbour `from` (the scheme of the last update or
    /// snapshot applied to it).
    pub fn replica_kind(&self, from: usize) -> Option<SchemeKind> {
        self.neighbour(from).map(|n| n.replica.kind())
    }

    /// Whether neighbour `from` is counted as live.
    pub fn is_live(&self, from: usize) -> bool {
        self.neighbour(from).is_some_and(|n| n.live)
    }

    /// Neighbour `from` restarted: it counts its iterations from 1 again and its replica
    /// started from zero. Forget what we had of it and expect its updates from 1 on (or the
    /// next snapshot, whatever its `seq`), of any known configuration version: a restarted
    /// node may come back in another one (module docs, "Starting at a version").
    pub fn rejoin(&mut self, from: usize) {
        if let Some(n) = self.neighbours.iter_mut().find(|n| n.index == from) {
            n.replica.reset();
            n.applied = 0;
            n.needs_resync = false;
            n.any_version = true;
            n.refused_run = 0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The continuity rule: fresh → initial replica; same kind → unchanged; into
    /// single-bit-projection → normalized (first basis vector for zero); otherwise unchanged.
    #[test]
    fn continuity_rule() {
        let a = [3.0, 4.0, 0.0];
        let sbp = SchemeKind::SingleBitProjection;
        let full = SchemeKind::Full;
        let sign = SchemeKind::SingleBitSign;
        assert_eq!(carried_replica(full, &a, true, sbp, 3), vec![1.0, 0.0, 0.0]);
        assert_eq!(carried_replica(full, &a, true, sign, 3), vec![0.0; 3]);
        assert_eq!(carried_replica(full, &a, false, sign, 3), a.to_vec());
        assert_eq!(carried_replica(sbp, &a, false, sbp, 3), a.to_vec());
        let unit = carried_replica(full, &a, false, sbp, 3);
        for (x, y) in unit.iter().zip([0.6, 0.8, 0.0]) {
            assert!((x - y).abs() < 1e-15, "{unit:?}");
        }
        assert_eq!(
            carried_replica(SchemeKind::NoCooperation, &[0.0; 3], false, sbp, 3),
            vec![1.0, 0.0, 0.0]
        );
        assert_eq!(
            carried_replica(sbp, &[0.6, 0.8, 0.0], false, full, 3),
            vec![0.6, 0.8, 0.0]
        );
    }
}
