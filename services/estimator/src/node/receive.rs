//! Taking a neighbour's update: in sequence order, under the version it was made in (switching
//! the replica to a newer one first), with the bounds of [`crate::limits`]; gaps, stale and
//! refused updates ([`ReceiveError`]); and an update with its keyframe as a networked node
//! gets it ([`NodeCore::deliver`], [`Delivered`]).
//!
//! Separate from the replicas' state and from resync: this is the ordering and refusal logic
//! of the wire, the one place an update is judged before it reaches a decoder.

use thiserror::Error;

use super::NodeCore;
use super::replica::{Target, carried_replica, decoder_at};
use crate::scheme::Payload;

/// Why an update was not applied.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ReceiveError {
    #[error("node {0} is not a neighbour")]
    NotANeighbour(usize),
    #[error(
        "update {got} from node {from} is not the next one ({expected}): replica needs a resync"
    )]
    Gap {
        from: usize,
        expected: u64,
        got: u64,
    },
    /// A duplicate or late update (`got < expected`), or one made under a configuration
    /// version older than the replica's (then `got` may be `>= expected`).
    #[error(
        "update {got} from node {from} is older than {expected} or than its replica's configuration: duplicate or late, ignored"
    )]
    Stale {
        from: usize,
        expected: u64,
        got: u64,
    },
    #[error("update from node {from} refused: {reason}")]
    Rejected {
        from: usize,
        reason: crate::error::DecodeError,
    },
    /// The update (or snapshot) was made under a configuration version this node does not know:
    /// nothing changed; deliver it again after [`NodeCore::add_config`].
    #[error("update from node {from} is of configuration version {version}, unknown here")]
    UnknownVersion { from: usize, version: u64 },
    /// Well formed but beyond what the sender can plausibly have sent (a sequence number too
    /// far past the last one applied, [`InputLimits`](crate::limits::InputLimits)): refused,
    /// counted, nothing changed.
    #[error("update or snapshot {got} from node {from} refused: {why}")]
    Implausible {
        from: usize,
        got: u64,
        why: &'static str,
    },
}

/// What [`NodeCore::deliver`] did with an update.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivered {
    /// Applied in sequence.
    Applied,
    /// The replica was behind (or the update skipped ahead) and took the keyframe.
    Resynced,
    /// Applied in sequence, but the keyframe it carried differed from the result: the replica
    /// took the keyframe.
    Repaired,
}

impl NodeCore {
    /// Applies update `seq` of neighbour `from` (0-based) to its replica, in sequence order,
    /// as of the replica's current configuration version.
    pub fn receive(
        &mut self,
        from: usize,
        seq: u64,
        payload: &Payload,
    ) -> Result<(), ReceiveError> {
        let version = self
            .neighbour(from)
            .ok_or(ReceiveError::NotANeighbour(from))?
            .version;
        self.receive_at(from, seq, version, payload)
    }

    /// What the replica in slot `pos` must switch to for an update or snapshot of `version`
    /// (`None`: nothing, it is the replica's version). Older than the replica's: `Stale`.
    pub(super) fn target(
        &self,
        pos: usize,
        seq: u64,
        version: u64,
    ) -> Result<Option<Target>, ReceiveError> {
        let n = &self.neighbours[pos];
        if version == n.version {
            return Ok(None);
        }
        if version < n.version && !n.any_version {
            return Err(ReceiveError::Stale {
                from: n.index,
                expected: n.applied + 1,
                got: seq,
            });
        }
        let v = self.version(version).ok_or(ReceiveError::UnknownVersion {
            from: n.index,
            version,
        })?;
        Ok(Some(Target {
            kind: v.kind,
            sigma: v.neighbours[pos].1,
            projection_std: v.projection_std,
        }))
    }

    /// Applies update `seq` of neighbour `from` (0-based), made under configuration `version`,
    /// to its replica, in sequence order. The first update of a newer version switches the
    /// replica to that version (module docs); an unknown version changes nothing.
    pub fn receive_at(
        &mut self,
        from: usize,
        seq: u64,
        version: u64,
        payload: &Payload,
    ) -> Result<(), ReceiveError> {
        let pos = self.slot(from).ok_or(ReceiveError::NotANeighbour(from))?;
        let applied = self.neighbours[pos].applied;
        if !self.limits.seq_ok((applied > 0).then_some(applied), seq) {
            self.counters.implausible += 1;
            self.counters.updates_rejected += 1;
            self.note_refusal(pos);
            return Err(ReceiveError::Implausible {
                from,
                got: seq,
                why: "sequence number implausibly far past the last one applied",
            });
        }
        let expected = applied.saturating_add(1);
        if seq < expected {
            self.note_refusal(pos);
            return Err(ReceiveError::Stale {
                from,
                expected,
                got: seq,
            });
        }
        if !self.limits.payload_ok(payload) {
            // a refused update is a lost one: the replica is behind until a resync
            self.neighbours[pos].needs_resync = true;
            self.counters.updates_rejected += 1;
            return Err(ReceiveError::Rejected {
                from,
                reason: crate::error::DecodeError::BeyondBound,
            });
        }
        let target = self.target(pos, seq, version)?;
        // The iterations between the last one applied and those this update carries: fine if
        // the sender sent nothing at any of them (a batched sender between batches), else
        // updates were lost. Across a version change the receiver cannot tell where the
        // sender switched, so there any skipped iteration counts as a gap (a resync).
        let skipped_to = seq.saturating_sub(payload.iterations());
        // the updates lost: those the skipped iterations should have brought, as far as the
        // replica's scheme says (a lower bound across a version change)
        let lost = self.neighbours[pos]
            .replica
            .kind()
            .sends_in(expected, skipped_to);
        let gap = lost > 0 || (target.is_some() && skipped_to >= expected);
        if gap || self.neighbours[pos].needs_resync {
            let n = &mut self.neighbours[pos];
            if !n.needs_resync {
                n.needs_resync = true;
                self.counters.updates_dropped += lost;
            }
            return Err(ReceiveError::Gap {
                from,
                expected,
                got: seq,
            });
        }
        let m = self.m;
        let n = &self.neighbours[pos];
        let (kind, std) = match target {
            Some(t) => (t.kind, t.projection_std),
            None => (n.replica.kind(), n.projection_std),
        };
        let projection = self.projections.get(seq, kind, std, m);
        let n = &mut self.neighbours[pos];
        let result = match target {
            None => n.replica.apply(payload, projection),
            Some(target) => {
                let start = carried_replica(
                    n.replica.kind(),
                    n.replica.estimate(),
                    n.applied == 0,
                    target.kind,
                    m,
                );
                let mut next = decoder_at(target, m, &start);
                let result = next.apply(payload, projection);
                if result.is_ok() {
                    n.replica = next;
                    n.version = version;
                    n.projection_std = target.projection_std;
                }
                result
            }
        };
        match result {
            Ok(()) => {
                n.applied = seq;
                n.any_version = false;
                n.refused_run = 0;
                self.counters.updates_received += 1;
                Ok(())
            }
            Err(reason) => {
                // a refused update is a lost one: the replica is behind until a resync
                n.needs_resync = true;
                self.counters.updates_rejected += 1;
                Err(ReceiveError::Rejected { from, reason })
            }
        }
    }

    /// Takes update `seq` of neighbour `from` (of configuration `version`) with the keyframe
    /// it may carry, as a networked node receives it:
    /// * a replica waiting for a resync takes the keyframe as a snapshot ([`Delivered::Resynced`]),
    ///   or refuses the update as a [`ReceiveError::Gap`] (hold it until the resync);
    /// * otherwise the update is applied in order ([`receive_at`](Self::receive_at)); a gap
    ///   with a keyframe resyncs from it; an update applied in order whose keyframe differs
    ///   from the replica it gave means the replica was wrong (a forged update taken in
    ///   sequence, say), and the keyframe replaces it ([`Delivered::Repaired`], counted), so any
    ///   corruption lasts at most until the sender's next keyframe.
    pub fn deliver(
        &mut self,
        from: usize,
        seq: u64,
        version: u64,
        payload: &Payload,
        keyframe: Option<&[f64]>,
    ) -> Result<Delivered, ReceiveError> {
        let pos = self.slot(from).ok_or(ReceiveError::NotANeighbour(from))?;
        if self.neighbours[pos].needs_resync {
            let behind = ReceiveError::Gap {
                from,
                expected: self.neighbours[pos].applied.saturating_add(1),
                got: seq,
            };
            return match keyframe {
                Some(kf) if self.apply_snapshot_at(from, seq, version, kf).is_ok() => {
                    Ok(Delivered::Resynced)
                }
                _ => Err(behind),
            };
        }
        match self.receive_at(from, seq, version, payload) {
            Ok(()) => match keyframe {
                Some(kf) if self.neighbours[pos].replica.state() != kf => {
                    self.apply_snapshot_at(from, seq, version, kf)?;
                    self.counters.repairs += 1;
                    Ok(Delivered::Repaired)
                }
                _ => Ok(Delivered::Applied),
            },
            Err(gap @ ReceiveError::Gap { .. }) => match keyframe {
                Some(kf) if self.apply_snapshot_at(from, seq, version, kf).is_ok() => {
                    Ok(Delivered::Resynced)
                }
                _ => Err(gap),
            },
            Err(e) => Err(e),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::node::NodeParams;
    use crate::scenario::Scenario;
    use crate::scheme::SchemeKind;

    /// A batched sender puts an update on the wire only at its batch ends. A receiver takes
    /// each batch as the next update (the held iterations are no gap), a lost batch as a gap,
    /// and an update of a new version after held iterations as a gap too; every resync is
    /// exact.
    #[test]
    fn batched_updates_skip_the_held_iterations() {
        let scenario = Scenario::frontier();
        let batched = 7;
        assert_eq!(
            scenario.schemes[batched].kind,
            SchemeKind::BatchedSingleBit { batch: 4 }
        );
        let mut a = NodeCore::new(&scenario, batched, 0, 3);
        let mut b = NodeCore::new(&scenario, batched, 1, 3);
        let run_to = |b: &mut NodeCore, t: u64| {
            let mut sent = Vec::new();
            while b.iteration() < t {
                let (seq, payload) = b.adapt_and_encode();
                assert_eq!(payload.is_held(), !b.kind().sends_at(seq), "{seq}");
                if !payload.is_held() {
                    sent.push((seq, payload));
                }
                b.combine();
            }
            sent
        };
        let sent = run_to(&mut b, 12);
        assert_eq!(sent.iter().map(|s| s.0).collect::<Vec<_>>(), [4, 8, 12]);
        assert_eq!(b.counters().updates_sent, 3);
        assert!(a.expects_update(1, 4) && !a.expects_update(1, 5));
        a.receive(1, 4, &sent[0].1).unwrap();
        // batch 8 lost
        assert!(matches!(
            a.receive(1, 12, &sent[2].1),
            Err(ReceiveError::Gap {
                expected: 5,
                got: 12,
                ..
            })
        ));
        assert_eq!(a.counters().updates_dropped, 1);
        let (seq, state) = b.snapshot();
        a.apply_snapshot(1, seq, &state).unwrap();
        let sent = run_to(&mut b, 16);
        a.receive(1, 16, &sent[0].1).unwrap();
        assert_eq!(a.replica_state(1).unwrap(), b.snapshot().1);
        // b switches to full mid-batch (after iteration 18): its next update is a gap here
        assert!(run_to(&mut b, 18).is_empty());
        b.add_config(&NodeParams::from_scenario(&scenario, 0, 1))
            .unwrap();
        b.switch_to(1).unwrap();
        a.add_config(&NodeParams::from_scenario(&scenario, 0, 1))
            .unwrap();
        let sent = run_to(&mut b, 20);
        assert!(matches!(
            a.receive_at(1, 19, 1, &sent[0].1),
            Err(ReceiveError::Gap { .. })
        ));
        let (seq, version, state) = b.snapshot_versioned();
        a.apply_snapshot_at(1, seq, version, &state).unwrap();
        assert_eq!(a.replica_state(1).unwrap(), b.snapshot().1);
        assert_eq!(a.counters().resyncs, 2);
        assert_eq!(
            a.counters().updates_dropped,
            1,
            "held iterations are no lost updates"
        );
    }

    #[test]
    fn gaps_stale_and_foreign_updates_are_refused() {
        let scenario = Scenario::paper_fig3();
        let mut a = NodeCore::new(&scenario, 3, 0, 1);
        let mut b = NodeCore::new(&scenario, 3, 1, 1);
        let (s1, p1) = b.adapt_and_encode();
        let (s2, p2) = b.adapt_and_encode();
        assert!(matches!(
            a.receive(1, s2, &p2),
            Err(ReceiveError::Gap { .. })
        ));
        assert_eq!(a.needs_resync().collect::<Vec<_>>(), vec![1]);
        assert!(matches!(
            a.receive(3, s1, &p1),
            Err(ReceiveError::NotANeighbour(3))
        ));
        let (seq, replica) = b.snapshot();
        a.apply_snapshot(1, seq, &replica).unwrap();
        assert!(matches!(
            a.receive(1, s1, &p1),
            Err(ReceiveError::Stale { .. })
        ));
        assert!(matches!(
            a.receive(1, seq + 1, &Payload::Estimate(vec![1.0; 6])),
            Err(ReceiveError::Rejected { .. })
        ));
    }
}
