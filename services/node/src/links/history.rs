//! The snapshots a node keeps of its own replica for its neighbours' resync queries: the last
//! [`SNAPSHOT_HISTORY`] distinct states, an unchanged state and version extending the last
//! entry (a batched node's held iterations share one). Pure: the `state` queryable
//! ([`super::serve`]) reads it under a lock.

use std::collections::VecDeque;

use diffusion_proto::Snapshot;

/// Distinct snapshots a node keeps for resync queries (the last states; the iterations a
/// batched node holds its bits share the state of its last batch, so one entry covers them).
pub(crate) const SNAPSHOT_HISTORY: usize = 64;

/// One state of the replica, from iteration `snapshot.seq` to `last` (the same state and
/// version throughout).
#[derive(Debug, Clone)]
pub(crate) struct Recorded {
    snapshot: Snapshot,
    last: u64,
}

impl Recorded {
    /// The snapshot as of iteration `seq` (within `snapshot.seq..=last`).
    fn at(&self, seq: u64) -> Snapshot {
        Snapshot {
            seq,
            ..self.snapshot.clone()
        }
    }
}

/// Adds the snapshot of the next iteration to `history`: it extends the last entry when the
/// state and version are unchanged, else it is a new entry (the oldest goes beyond
/// [`SNAPSHOT_HISTORY`]).
pub(crate) fn record(history: &mut VecDeque<Recorded>, snapshot: Snapshot) {
    if let Some(last) = history.back_mut()
        && last.last + 1 == snapshot.seq
        && last.snapshot.config_version == snapshot.config_version
        && last.snapshot.replica == snapshot.replica
    {
        last.last = snapshot.seq;
        return;
    }
    if history.len() == SNAPSHOT_HISTORY {
        history.pop_front();
    }
    history.push_back(Recorded {
        last: snapshot.seq,
        snapshot,
    });
}

/// The snapshot as of iteration `seq` if `history` still has it, or the latest (`None`).
pub(crate) fn recorded(history: &VecDeque<Recorded>, seq: Option<u64>) -> Option<Snapshot> {
    match seq {
        Some(seq) => history
            .iter()
            .find(|r| (r.snapshot.seq..=r.last).contains(&seq))
            .map(|r| r.at(seq)),
        None => history.back().map(|r| r.at(r.last)),
    }
}

/// The latest iteration `history` holds (0: none).
pub(crate) fn latest(history: &VecDeque<Recorded>) -> u64 {
    history.back().map_or(0, |r| r.last)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn snapshot(seq: u64, version: u64, x: f64) -> Snapshot {
        Snapshot {
            sender: 1,
            seq,
            config_version: version,
            replica: vec![x, -x],
        }
    }

    /// A batched node's held iterations share its last batch's state: one entry covers them,
    /// so a resync query for any of them is answered long after 64 iterations, and a changed
    /// state or version starts a new entry.
    #[test]
    fn unchanged_states_share_one_entry() {
        let mut h = VecDeque::new();
        for t in 1..=1000 {
            // a new state every 100 iterations
            record(&mut h, snapshot(t, 0, (t / 100) as f64));
        }
        assert_eq!(h.len(), 11);
        let s = recorded(&h, Some(150)).expect("still there");
        assert_eq!((s.seq, s.replica[0]), (150, 1.0));
        let s = recorded(&h, None).expect("latest");
        assert_eq!((s.seq, s.replica[0]), (1000, 10.0));
        assert!(recorded(&h, Some(1001)).is_none());
        // same state, new version: a new entry
        record(&mut h, snapshot(1001, 1, 10.0));
        assert_eq!(h.len(), 12);
        assert_eq!(recorded(&h, Some(1001)).map(|s| s.config_version), Some(1));
        assert_eq!(recorded(&h, Some(1000)).map(|s| s.config_version), Some(0));
        // a changing state: one entry per iteration, the oldest evicted beyond the bound
        for t in 1002..1002 + SNAPSHOT_HISTORY as u64 {
            record(&mut h, snapshot(t, 1, t as f64));
        }
        assert_eq!(h.len(), SNAPSHOT_HISTORY);
        assert!(recorded(&h, Some(1001)).is_none());
        assert!(recorded(&h, Some(1002)).is_some());
    }
}
