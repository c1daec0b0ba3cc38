//! Resync: the snapshot a node serves of itself ([`NodeCore::snapshot`]), a neighbour's
//! snapshot replacing its replica ([`NodeCore::apply_snapshot_at`]), and the recovery of a
//! replica after [`RECOVER_AFTER`] refusals in a row.
//!
//! Separate from receiving updates: a snapshot is a whole state, checked into a fresh decoder,
//! not an update applied in order; it is how a replica that fell behind becomes exact again.

use super::{NodeCore, ReceiveError};
use crate::limits::RECOVER_AFTER;
use crate::scheme::Decoder;

impl NodeCore {
    /// `(seq, replica)`: what every neighbour holds of this node after its last update (the
    /// replica's whole [`state`](Decoder::state): for the adaptive schemes `a` and the steps).
    pub fn snapshot(&self) -> (u64, Vec<f64>) {
        (self.t, self.own_replica.state())
    }

    /// `(seq, version, replica)`: [`snapshot`](Self::snapshot) with the configuration version
    /// the replica is in (after a switch at this boundary: the new one, and the replica is the
    /// continuity rule's start).
    pub fn snapshot_versioned(&self) -> (u64, u64, Vec<f64>) {
        (self.t, self.current.version, self.own_replica.state())
    }

    /// Replaces the replica of neighbour `from` by its snapshot `(seq, replica)`, as of the
    /// replica's current configuration version.
    pub fn apply_snapshot(
        &mut self,
        from: usize,
        seq: u64,
        replica: &[f64],
    ) -> Result<(), ReceiveError> {
        let version = self
            .neighbour(from)
            .ok_or(ReceiveError::NotANeighbour(from))?
            .version;
        self.apply_snapshot_at(from, seq, version, replica)
    }

    /// Replaces the replica of neighbour `from` by its snapshot `(seq, version, replica)`
    /// ([`snapshot_versioned`](Self::snapshot_versioned)); the replica takes the snapshot's
    /// version. An unknown version, or one older than the replica's, changes nothing.
    pub fn apply_snapshot_at(
        &mut self,
        from: usize,
        seq: u64,
        version: u64,
        replica: &[f64],
    ) -> Result<(), ReceiveError> {
        let pos = self.slot(from).ok_or(ReceiveError::NotANeighbour(from))?;
        let applied = self.neighbours[pos].applied;
        if !self.limits.seq_ok((applied > 0).then_some(applied), seq) {
            self.counters.implausible += 1;
            // a long partition ends the same way as a lie: after enough of them, start over
            self.note_refusal(pos);
            return Err(ReceiveError::Implausible {
                from,
                got: seq,
                why: "snapshot implausibly far past the last update applied",
            });
        }
        if !self.limits.values_ok(replica) {
            return Err(ReceiveError::Rejected {
                from,
                reason: crate::error::DecodeError::BeyondBound,
            });
        }
        let target = self.target(pos, seq, version)?;
        let m = self.m;
        let n = &mut self.neighbours[pos];
        // the snapshot is a whole state of the snapshot's version: checked into a new decoder,
        // so a refused one changes nothing
        let mut next = match target {
            Some(target) => Decoder::new(target.kind, m, target.sigma),
            None => n.replica.clone(),
        };
        if let Err(reason) = next.set_state(replica) {
            return Err(ReceiveError::Rejected { from, reason });
        }
        n.replica = next;
        if let Some(target) = target {
            n.version = version;
            n.projection_std = target.projection_std;
        }
        n.applied = seq;
        n.any_version = false;
        n.needs_resync = false;
        n.refused_run = 0;
        self.counters.resyncs += 1;
        Ok(())
    }

    /// A refused update or snapshot of the neighbour in slot `pos` (stale or implausible):
    /// after [`RECOVER_AFTER`] in a row (nothing accepted in between) the replica starts over
    /// from its sender's next snapshot, whatever its seq ([`limits`](crate::limits)).
    pub(super) fn note_refusal(&mut self, pos: usize) {
        let n = &mut self.neighbours[pos];
        n.refused_run = n.refused_run.saturating_add(1);
        if n.refused_run >= RECOVER_AFTER {
            n.applied = 0;
            n.any_version = true;
            n.needs_resync = true;
            n.refused_run = 0;
            self.counters.recoveries += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::node::tests::lockstep;
    use crate::scenario::Scenario;

    /// Lost updates mark the replica for resync; after the resync it equals the sender's.
    #[test]
    fn lost_updates_resync_to_the_exact_replica() {
        let mut scenario = Scenario::paper_fig3();
        scenario
            .schemes
            .extend(Scenario::frontier().schemes.into_iter().skip(4));
        for s in [2, 3, 4, 5, 6, 7, 8, 9] {
            let mut dropped = 0;
            let nodes = lockstep(&scenario, s, 5, 300, |t, from, to| {
                let lose = (t * 31 + from as u64 * 7 + to as u64 * 3).is_multiple_of(10);
                dropped += u64::from(lose);
                !lose
            });
            assert!(dropped > 0);
            for node in &nodes {
                assert!(node.needs_resync().next().is_none());
                assert!(node.counters().resyncs > 0);
                for &k in scenario.topology.neighbours(node.index()) {
                    let theirs = nodes[k].snapshot().1;
                    let n = node.neighbours.iter().find(|n| n.index == k).unwrap();
                    assert_eq!(n.replica.state(), theirs);
                }
                assert!(node.msd().is_some_and(f64::is_finite));
            }
        }
    }
}
