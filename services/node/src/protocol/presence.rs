//! Who counts in the combination: a neighbour whose liveliness token went away (or, when a
//! staleness bound is given, that has not been heard of for that long) is left out and the
//! weights renormalize; one whose token came back after a restart is reset, expected from its
//! update 1 again (or from the round it joins a lockstep network at), and counts again once
//! something of its new life arrived. Also the back-pressure of unpaced free-running nodes.

use std::time::Duration;

use diffusion_estimator::scheme::SchemeKind;

use super::{Notice, Protocol};

/// How many iterations an unpaced node may run ahead of a live neighbour's last update it
/// applied ([`Protocol::holds_back`]): enough to keep both busy, far below the update queue's
/// bound, so that a fast node waits instead of flooding a slow one.
pub(crate) const AHEAD: u64 = 16;

/// What the shell observed of one neighbour (its liveliness subscriber and telemetry).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct Signals {
    /// Its liveliness token is present.
    pub alive: bool,
    /// Arrivals of its token so far (more than one: it restarted).
    pub arrivals: u64,
    /// Its telemetry messages received so far.
    pub reports: u64,
    /// The configuration version its latest telemetry names.
    pub version: u64,
    /// The link to it is cut (fault injection: nothing of it arrives).
    pub cut: bool,
}

impl Protocol {
    /// Follows the neighbours' presence as of `now`: `signals(slot)` is what the shell sees of
    /// slot `slot`; `stale_after` (free-running) is how long a neighbour may be silent and
    /// still count.
    pub fn refresh_presence(
        &mut self,
        now: Duration,
        stale_after: Option<Duration>,
        signals: impl Fn(usize) -> Signals,
    ) {
        for slot in 0..self.peers.len() {
            let s = signals(slot);
            let k = self.peers[slot].k;
            let peer = &mut self.peers[slot];
            if s.arrivals > peer.seen_arrivals {
                if peer.seen_arrivals > 0 {
                    self.notices.push(Notice::Restarted { k });
                    self.core.rejoin(k);
                    peer.pending.clear();
                    peer.joining = true;
                }
                peer.seen_arrivals = s.arrivals;
                peer.last_heard = now;
            }
            // a neighbour that batches its updates (by its replica, or by the version its
            // telemetry names: it may just have switched) is heard of through its telemetry
            // too, unless fault injection cuts the link (a partition cuts everything)
            if s.reports != peer.seen_reports {
                peer.seen_reports = s.reports;
                let batched = self
                    .core
                    .replica_kind(k)
                    .is_some_and(SchemeKind::holds_updates)
                    || self
                        .core
                        .version_kind(s.version)
                        .is_some_and(SchemeKind::holds_updates);
                if batched && !s.cut {
                    peer.last_heard = now;
                }
            }
            let fresh = stale_after.is_none_or(|d| now.saturating_sub(peer.last_heard) < d);
            // a restarted neighbour counts again once its replica holds something of its new
            // life (an update applied, or its snapshot): until then it is the reset one
            if peer.joining
                && self.core.applied(k).is_some_and(|a| a > 0)
                && !self.core.is_behind(k)
            {
                peer.joining = false;
            }
            let revoked = self.revoked.binary_search(&k).is_ok();
            let live = s.alive && fresh && !peer.joining && !revoked;
            if live != self.core.is_live(k) {
                self.notices.push(Notice::Live { k, live });
                self.core.set_live(k, live);
            }
        }
    }

    /// Whether neighbour slot `slot` restarted and its replica holds nothing of its new life
    /// yet.
    pub fn is_joining(&self, slot: usize) -> bool {
        self.peers.get(slot).is_some_and(|p| p.joining)
    }

    /// Whether a lockstep round waits for neighbour slot `slot`'s update of round `t`: its
    /// token is present (`alive`) and it counts live (as of the last
    /// [`refresh_presence`](Self::refresh_presence)), its scheme sends at `t`, its replica is
    /// not already past `t` (a rejoined neighbour's first snapshot may be ahead of this node's
    /// round), and it is not a restarted neighbour whose replica holds nothing of its new life
    /// yet (it starts at the round the network is at, not at `t`).
    pub fn waits_for(&self, slot: usize, t: u64, alive: bool) -> bool {
        let k = self.peers[slot].k;
        alive
            && self.core.is_live(k)
            && !self.peers[slot].joining
            && self.core.applied(k).is_none_or(|a| a < t)
            && self.core.expects_update(k, t)
    }

    /// Unpaced free-running (back-pressure instead of loss): whether iteration `t` must wait
    /// for a neighbour that is live, linked and not rejoining, whose last update applied is
    /// more than [`AHEAD`] iterations (plus its sending period) behind. The slowest node never
    /// waits, so nobody does forever; a neighbour that falls silent stops counting once it is
    /// stale ([`Self::refresh_presence`]). `signals` as there (only `alive` and `cut` matter).
    pub fn holds_back(&self, t: u64, signals: impl Fn(usize) -> Signals) -> bool {
        (0..self.peers.len()).any(|slot| {
            let peer = &self.peers[slot];
            let k = peer.k;
            let period = self.core.replica_kind(k).map_or(1, SchemeKind::send_period);
            let s = signals(slot);
            s.alive
                && self.core.is_live(k)
                && !peer.joining
                && !s.cut
                && self
                    .core
                    .applied(k)
                    .is_some_and(|a| a.saturating_add(AHEAD + period) < t)
        })
    }
}
