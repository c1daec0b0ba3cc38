//! The node's own iteration: adapt to the iteration's observation (the synthetic source's or
//! an external one), encode what goes out and update the node's own replica of itself, and
//! where the count of iterations starts ([`NodeCore::start_at`]).
//!
//! Separate from receiving and combining, the other parts of a round: this is the half that
//! depends only on the node itself (its data, its attacker in red-team runs, its encoder).

use super::NodeCore;
use super::replica::{Target, carried_replica, decoder_at};
use crate::scheme::{Encoder, Payload, SchemeKind, adapt};

impl NodeCore {
    /// Iteration `t + 1` on the synthetic source: adapts to its next observation and returns
    /// `(seq, payload)` to send (of version [`config_version`](Self::config_version)).
    pub fn adapt_and_encode(&mut self) -> (u64, Payload) {
        let t = self.t + 1;
        if self.walk.drifts()
            && let Some(target) = &mut self.target
        {
            target.copy_from_slice(self.walk.at(t));
        }
        let target = self.target.as_deref().unwrap_or(&self.phi);
        let d = self.source.sample(t, target, &mut self.u);
        self.encode_next(d)
    }

    /// Iteration `t + 1` on an external observation `(u, d)`: adapts and returns
    /// `(seq, payload)` to send. Refuses a regressor of the wrong dimension or a value that is
    /// not finite, and changes nothing then.
    pub fn adapt_and_encode_with(
        &mut self,
        u: &[f64],
        d: f64,
    ) -> Result<(u64, Payload), crate::error::DecodeError> {
        if u.len() != self.m {
            return Err(crate::error::DecodeError::WrongDimension {
                expected: self.m,
                got: u.len(),
            });
        }
        if !d.is_finite() || u.iter().any(|x| !x.is_finite()) {
            return Err(crate::error::DecodeError::NotFinite);
        }
        self.u.copy_from_slice(u);
        Ok(self.encode_next(d))
    }

    fn encode_next(&mut self, d: f64) -> (u64, Payload) {
        self.t += 1;
        let t = self.t;
        let e = adapt(&self.w, &self.u, d, self.current.mu, &mut self.phi);
        self.last_error_sq = e * e;
        self.last_d = d;
        let mut payload = Payload::Nothing;
        let projection =
            self.projections
                .get(t, self.current.kind, self.current.projection_std, self.m);
        let lies = match (&mut self.attacker, self.target.as_deref()) {
            (Some(liar), Some(w_o)) => liar.broadcast(t, &self.phi, w_o, &mut self.lie),
            // without w_o, a falsify liar needs its own target (the caller checks)
            (Some(liar), None) => liar.broadcast(t, &self.phi, &self.phi, &mut self.lie),
            (None, _) => false,
        };
        let sent = if lies { &self.lie } else { &self.phi };
        self.encoder.encode(sent, projection, &mut payload);
        // our own copy of what every neighbour now holds of us
        let _ = self.own_replica.apply(&payload, projection);
        self.counters.payload_bits_sent += payload.bits();
        if !payload.is_held() {
            self.counters.updates_sent += 1;
        }
        (t, payload)
    }

    /// A node that starts inside a running lockstep network: its next iteration is
    /// `round + 1`, the network's. Only before its first iteration (`false`, and nothing
    /// changes, otherwise or beyond [`MAX_SEQ`](crate::limits::MAX_SEQ)). The data source,
    /// the drifting target and the projections are random access, so they seek there; the
    /// estimate and the replicas start from zero as at any start (the neighbours reset theirs
    /// of this node when they see it come back, [`rejoin`](Self::rejoin), and its first
    /// update, at `round + 1`, is a gap to them: they take its snapshot).
    pub fn start_at(&mut self, round: u64) -> bool {
        if self.t != 0 || round > crate::limits::MAX_SEQ {
            return false;
        }
        self.t = round;
        self.started_at = round;
        true
    }

    /// A node that restarts into a running network starts from `estimate` (what its
    /// neighbours hold) instead of zero: its estimate, and what its neighbours will hold of it
    /// (its encoder's reference and its own replica, carried as a scheme switch carries them),
    /// so that its first update's keyframe hands them a warm replica and the resilient
    /// combination has nothing to leave out while it would otherwise re-converge. Only before
    /// its first iteration, with `m` finite values within the input limits (`false`, and
    /// nothing changes, otherwise).
    pub fn warm_start(&mut self, estimate: &[f64]) -> bool {
        let max = self.limits.max_abs_value;
        if self.t != self.started_at
            || estimate.len() != self.m
            || estimate.iter().any(|x| !x.is_finite() || x.abs() > max)
        {
            return false;
        }
        self.w.copy_from_slice(estimate);
        self.phi.copy_from_slice(estimate);
        let kind = self.current.kind;
        let start = carried_replica(SchemeKind::Full, estimate, false, kind, self.m);
        let target = Target {
            kind,
            sigma: self.current.sigma,
            projection_std: self.current.projection_std,
        };
        self.own_replica = decoder_at(target, self.m, &start);
        self.encoder = Encoder::new(kind, self.m, self.current.sigma);
        self.encoder.set_replica(&start);
        true
    }

    /// The iteration the node started after: 0, or the round it joined a running lockstep
    /// network at ([`start_at`](Self::start_at)); it ran `iteration() - started_at()`
    /// iterations.
    pub fn started_at(&self) -> u64 {
        self.started_at
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::NodeSource;
    use crate::scenario::Scenario;

    /// A node that joins a running lockstep network at round `R` draws the observation of
    /// iteration `R + 1` (the simulator's), its first update is `R + 1`, and it starts from a
    /// zero estimate (its a-priori error is `d(R + 1)` itself); it can do so only before its
    /// first iteration, and not past the bound on sequence numbers.
    #[test]
    fn a_node_joining_at_a_round_draws_that_rounds_observation() {
        let scenario = Scenario::paper_fig3();
        let (index, seed, round) = (2, 7, 500);
        let mut node = NodeCore::new(&scenario, 0, index, seed);
        assert!(!node.start_at(crate::limits::MAX_SEQ + 1));
        assert!(node.start_at(round));
        let (seq, _) = node.adapt_and_encode();
        assert_eq!(seq, round + 1);
        assert_eq!(node.iteration(), round + 1);
        let draw = scenario.data.draw_trial(scenario.nodes(), seed);
        let mut source = NodeSource::new(seed, index, &scenario.data, draw.noise_variance[index]);
        let mut u = vec![0.0; scenario.dimension()];
        let d = source.sample(round + 1, &draw.target, &mut u);
        assert_eq!(node.squared_error(), d * d);
        assert!(!node.start_at(10), "only before the first iteration");
        assert_eq!(node.iteration(), round + 1);
    }
}
