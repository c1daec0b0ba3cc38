//! What one lockstep round waits for. Round `t` waits for the update `t` of every live
//! neighbour whose scheme sends at `t`; an update that arrives ahead of its round is held for
//! it (bounded), a late one is applied in order (or refused as stale when a resync covered it
//! already). Whoever is still missing when the round's grace ends, and whoever is behind, is
//! resynced from its `state` queryable by the shell ([`Round::to_resync`]).

use diffusion_proto::WireUpdate;

use super::Protocol;

/// Updates held per neighbour that arrived ahead of their round.
pub(crate) const EARLY: usize = 64;

/// The neighbour slots round `t` still waits for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Round {
    pub t: u64,
    missing: Vec<usize>,
}

impl Round {
    /// Every update the round waits for arrived.
    pub fn is_complete(&self) -> bool {
        self.missing.is_empty()
    }

    /// The slots still missing.
    #[cfg(test)]
    pub fn missing(&self) -> &[usize] {
        &self.missing
    }
}

impl Protocol {
    /// Starts round `t` (our update `t` is out): the slots it waits for (`alive(slot)`: the
    /// slot's liveliness token is present), less those whose update `t` was held for it, which
    /// are delivered now.
    pub fn begin_round(&mut self, t: u64, alive: impl Fn(usize) -> bool) -> Round {
        let mut missing: Vec<usize> = (0..self.peers.len())
            .filter(|&s| self.waits_for(s, t, alive(s)))
            .collect();
        // (an update is held only ahead of its round, and its round takes it)
        for slot in 0..self.peers.len() {
            if let Some(u) = self.peers[slot].early.remove(&t) {
                self.deliver(slot, u);
                missing.retain(|&x| x != slot);
            }
        }
        Round { t, missing }
    }

    /// An update of neighbour slot `slot` received during `round`: applied now if it is of
    /// this round (no longer missing) or late, held if it is ahead (at most [`EARLY`] per
    /// neighbour; beyond, it is dropped and its round resyncs).
    pub fn take(&mut self, round: &mut Round, slot: usize, update: WireUpdate) {
        if update.seq > round.t {
            if let Some(p) = self.peers.get_mut(slot)
                && p.early.len() < EARLY
            {
                p.early.insert(update.seq, update);
            }
            return;
        }
        if update.seq == round.t {
            round.missing.retain(|&x| x != slot);
        }
        self.deliver(slot, update);
    }

    /// After the round's grace: the slots to resync, in order (those still missing and those
    /// whose replica is behind), each with the seq to ask for: round `t`, or for a rejoined
    /// neighbour that of its first update held (its life before that is not served).
    pub fn to_resync(&self, round: Round) -> Vec<(usize, Option<u64>)> {
        let mut slots = round.missing;
        slots.extend(self.behind());
        slots.sort_unstable();
        slots.dedup();
        slots
            .into_iter()
            .map(|slot| {
                let at = if self.is_joining(slot) {
                    self.resync_seq(slot)
                } else {
                    Some(round.t)
                };
                (slot, at)
            })
            .collect()
    }
}
