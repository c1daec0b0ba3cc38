//! An update from the bytes on a neighbour's key to the core: checked (decodes, names the
//! key's node, no more values than the dimension allows), applied in sequence order with its
//! keyframe, or held while the neighbour's replica waits for a resync (a keyframe, or the
//! resync's answer, releases what is held) or for a configuration version not received yet.
//! A revoked neighbour's updates and state are dropped unread.

use std::time::Duration;

use diffusion_estimator::node::{Delivered, ReceiveError};
use diffusion_proto::WireUpdate;

use super::{Notice, Protocol};

/// Updates a node holds per neighbour while that neighbour's replica waits for a resync.
pub(crate) const PENDING: usize = 256;

impl Protocol {
    /// Decodes bytes received on the update key of neighbour slot `slot`; `None` (counted,
    /// noticed) when malformed, when the update names another sender than that key's (a
    /// forgery), or when it carries more values than any scheme of this dimension sends.
    pub fn check_update(&mut self, slot: usize, bytes: &[u8]) -> Option<WireUpdate> {
        let from = self.peers.get(slot)?.k;
        if self.is_revoked(from) {
            // unread: a revoked identity gets no say, not even a log line per message
            self.counts.revoked += 1;
            return None;
        }
        let update = match WireUpdate::decode(bytes) {
            Ok(u) => u,
            Err(error) => {
                self.counts.malformed += 1;
                self.notices.push(Notice::Malformed { slot, from, error });
                return None;
            }
        };
        if update.sender as usize != from + 1 {
            self.counts.forged += 1;
            self.notices.push(Notice::ForgedSender {
                slot,
                from,
                named: update.sender,
            });
            return None;
        }
        // a replica's whole state is at most 3m values (the adaptive schemes); a payload at most m
        let m = self.core.dimension();
        let oversize = update.payload.values_len() > m
            || update.keyframe.as_ref().is_some_and(|k| k.len() > 3 * m);
        if oversize {
            self.counts.forged += 1;
            self.notices.push(Notice::Oversize { slot, from, m });
            return None;
        }
        Some(update)
    }

    /// Neighbour slot `slot` was heard from at `now` (a checked update of it arrived).
    pub fn heard(&mut self, slot: usize, now: Duration) {
        if let Some(p) = self.peers.get_mut(slot) {
            p.last_heard = now;
        }
    }

    /// Applies an update of neighbour slot `slot` in sequence order, with its keyframe
    /// ([`NodeCore::deliver`](diffusion_estimator::node::NodeCore::deliver)). While the
    /// replica is behind, updates are held (a keyframe, or the resync answer, releases them).
    pub fn deliver(&mut self, slot: usize, update: WireUpdate) {
        let Some(from) = self.peers.get(slot).map(|p| p.k) else {
            return;
        };
        match self.core.deliver(
            from,
            update.seq,
            update.config_version,
            &update.payload,
            update.keyframe.as_deref(),
        ) {
            Ok(Delivered::Applied) => {}
            Ok(Delivered::Resynced | Delivered::Repaired) => self.release(slot, update.seq),
            Err(ReceiveError::Gap { .. }) => self.hold(slot, update),
            Err(ReceiveError::Rejected { reason, .. }) => self.notices.push(Notice::Refused {
                slot,
                from,
                seq: update.seq,
                reason,
            }),
            Err(error @ ReceiveError::Implausible { .. }) => {
                self.notices.push(Notice::Implausible { slot, error })
            }
            Err(ReceiveError::UnknownVersion { version, .. }) => {
                // encoded under a configuration this node has not received yet: held until
                // that configuration arrives (or the next resync of that neighbour)
                self.notices.push(Notice::UnknownVersion {
                    slot,
                    from,
                    version,
                });
                self.hold(slot, update);
            }
            Err(ReceiveError::Stale { .. }) | Err(ReceiveError::NotANeighbour(_)) => {}
        }
    }

    /// Holds an update of slot `slot` until its replica is repaired, at most [`PENDING`] (the
    /// oldest go first).
    fn hold(&mut self, slot: usize, update: WireUpdate) {
        let pending = &mut self.peers[slot].pending;
        pending.insert(update.seq, update);
        if pending.len() > PENDING {
            pending.pop_first();
        }
    }

    /// How many updates of slot `slot` are held.
    #[cfg(test)]
    pub fn held(&self, slot: usize) -> usize {
        self.peers.get(slot).map_or(0, |p| p.pending.len())
    }

    /// The seq to resync neighbour slot `slot` at: that of the newest update held from it (its
    /// sender recorded the snapshot before publishing it, and the held ones after it are
    /// released), or `None` (its latest) when nothing is held.
    pub fn resync_seq(&self, slot: usize) -> Option<u64> {
        self.peers
            .get(slot)
            .and_then(|p| p.pending.last_key_value())
            .map(|(&seq, _)| seq)
    }

    /// Applies a resync snapshot of neighbour `k` (made under configuration `version`) if its
    /// replica is behind it, then the updates held after it.
    pub fn resynced(&mut self, k: usize, seq: u64, version: u64, replica: &[f64]) {
        let Some(slot) = self.slot(k) else { return };
        if self.is_revoked(k) {
            return;
        }
        let newer = self.core.applied(k).is_some_and(|a| seq > a);
        if (self.core.is_behind(k) || newer)
            && self
                .core
                .apply_snapshot_at(k, seq, version, replica)
                .is_ok()
        {
            self.release(slot, seq);
        }
    }

    /// After a snapshot at `seq`: the held updates after it, in order.
    fn release(&mut self, slot: usize, seq: u64) {
        let from = self.peers[slot].k;
        let held = std::mem::take(&mut self.peers[slot].pending);
        for (s, u) in held.into_iter().filter(|(s, _)| *s > seq) {
            if self.core.is_behind(from) {
                self.peers[slot].pending.insert(s, u);
            } else {
                let _ = self.core.receive_at(from, s, u.config_version, &u.payload);
            }
        }
    }

    /// Delivers again the updates held for neighbours whose replicas are not behind (those
    /// held for an unknown configuration version).
    pub(super) fn retry_held(&mut self) {
        for slot in 0..self.peers.len() {
            if self.peers[slot].pending.is_empty() || self.core.is_behind(self.peers[slot].k) {
                continue;
            }
            for (_, u) in std::mem::take(&mut self.peers[slot].pending) {
                self.deliver(slot, u);
            }
        }
    }
}
