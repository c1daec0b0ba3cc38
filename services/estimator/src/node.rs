//! One node of a deployed network, as a sans-IO state machine.
//!
//! [`NodeCore`] is everything a networked node computes, with none of the networking: the
//! async shell feeds it the iteration's observation and the updates that arrived, and sends
//! what it returns. It draws the same observations as the simulator (same seeded streams) and
//! runs the same encoder, decoders and combination, so a lockstep network of `NodeCore`s with
//! seed `S` reproduces the simulator's trial with seed `S` exactly (a test checks it).
//!
//! Per neighbour it keeps a replica ([`Decoder`]) that only ever applies updates in sequence
//! order: an update that skips ahead means one was lost, and the replica is marked for resync
//! (its sender's [`NodeCore::snapshot`]) instead of being silently wrong. A neighbour can be
//! marked down; the combination then renormalizes its weights over the live neighbours, and
//! uses the exact weights again once all are back.

use thiserror::Error;

use crate::data::{NodeSource, TrialDraw};
use crate::projection::{Projection, ProjectionSource};
use crate::scenario::Scenario;
use crate::scheme::{Decoder, Encoder, Payload, SchemeKind, adapt, combine, squared_distance};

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
    #[error("update {got} from node {from} is older than {expected}: duplicate or late, ignored")]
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
}

/// What a node knows of one neighbour.
#[derive(Debug, Clone)]
struct Neighbour {
    /// 0-based index.
    index: usize,
    weight: f64,
    replica: Decoder,
    /// Sequence number of the last update applied (0: none yet).
    applied: u64,
    live: bool,
    needs_resync: bool,
}

/// Counters a node reports in its telemetry.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NodeCounters {
    pub payload_bits_sent: u64,
    pub updates_received: u64,
    pub updates_dropped: u64,
    pub updates_rejected: u64,
    pub resyncs: u64,
}

/// One node of a network running one scheme.
#[derive(Debug, Clone)]
pub struct NodeCore {
    index: usize,
    kind: SchemeKind,
    m: usize,
    mu: f64,
    self_weight: f64,
    projection_std: f64,
    w: Vec<f64>,
    phi: Vec<f64>,
    /// The regressor of the current iteration (reused buffer).
    u: Vec<f64>,
    encoder: Encoder,
    /// The replica every neighbour holds of this node's `phi` (served for resync).
    own_replica: Decoder,
    neighbours: Vec<Neighbour>,
    source: NodeSource,
    /// `w_o` when the node knows it (the synthetic source does; external data may not).
    target: Option<Vec<f64>>,
    projections: ProjectionSource,
    projection: Projection,
    projection_t: u64,
    g: Vec<f64>,
    t: u64,
    last_error_sq: f64,
    counters: NodeCounters,
}

impl NodeCore {
    /// Node `index` (0-based) of `scenario`'s scheme `scheme`, in the trial with seed `seed`.
    pub fn new(scenario: &Scenario, scheme: usize, index: usize, seed: u64) -> Self {
        let spec = &scenario.schemes[scheme];
        let m = scenario.dimension();
        let kind = spec.kind;
        let draw: TrialDraw = scenario.data.draw_trial(scenario.nodes(), seed);
        let (self_weight, neighbours) = if kind.cooperates() {
            let weights = &scenario.weights;
            let neighbours = weights
                .neighbour_weights(index)
                .iter()
                .map(|&(k, weight)| Neighbour {
                    index: k,
                    weight,
                    replica: Decoder::new(kind, m, spec.sigma[k]),
                    applied: 0,
                    live: true,
                    needs_resync: false,
                })
                .collect();
            (weights.self_weight(index), neighbours)
        } else {
            (1.0, Vec::new())
        };
        Self {
            index,
            kind,
            m,
            mu: spec.mu[index],
            self_weight,
            projection_std: spec.projection_std,
            w: vec![0.0; m],
            phi: vec![0.0; m],
            u: vec![0.0; m],
            encoder: Encoder::new(kind, m, spec.sigma[index]),
            own_replica: Decoder::new(kind, m, spec.sigma[index]),
            neighbours,
            source: NodeSource::new(seed, index, &scenario.data, draw.noise_variance[index]),
            target: Some(draw.target),
            projections: ProjectionSource::new(seed),
            projection: Projection::none(),
            projection_t: 0,
            g: Vec::new(),
            t: 0,
            last_error_sq: 0.0,
            counters: NodeCounters::default(),
        }
    }

    pub fn index(&self) -> usize {
        self.index
    }

    /// Iterations done.
    pub fn iteration(&self) -> u64 {
        self.t
    }

    /// The current estimate `w_i`.
    pub fn estimate(&self) -> &[f64] {
        &self.w
    }

    /// `||w_o - w_i||^2` when the node knows `w_o` (the synthetic source does).
    pub fn msd(&self) -> Option<f64> {
        self.target
            .as_deref()
            .map(|target| squared_distance(&self.w, target))
    }

    /// Sets (or forgets) the `w_o` the MSD is measured against: for external data, the
    /// synthetic source's `w_o` means nothing.
    pub fn set_target(&mut self, target: Option<Vec<f64>>) {
        self.target = target;
    }

    /// The dimension `m`.
    pub fn dimension(&self) -> usize {
        self.m
    }

    /// Whether this node exchanges anything with its neighbours (not `no-cooperation`).
    pub fn cooperates(&self) -> bool {
        self.kind.cooperates()
    }

    /// Whether the replicas of this scheme carry state between updates, so that a lost update
    /// leaves them wrong until a resync (every scheme but `full` and `no-cooperation`).
    pub fn stateful(&self) -> bool {
        !matches!(self.kind, SchemeKind::Full | SchemeKind::NoCooperation)
    }

    /// The seq of the last update (or snapshot) applied to neighbour `from`'s replica.
    pub fn applied(&self, from: usize) -> Option<u64> {
        self.neighbours
            .iter()
            .find(|n| n.index == from)
            .map(|n| n.applied)
    }

    /// What this node holds of neighbour `from`'s `phi` (its replica), for inspection: after
    /// update [`applied`](Self::applied) it must equal the sender's
    /// [`snapshot`](Self::snapshot) at that seq, unless [`is_behind`](Self::is_behind).
    pub fn replica(&self, from: usize) -> Option<&[f64]> {
        self.neighbours
            .iter()
            .find(|n| n.index == from)
            .map(|n| n.replica.estimate())
    }

    /// Whether the replica of neighbour `from` waits for a resync.
    pub fn is_behind(&self, from: usize) -> bool {
        self.neighbours
            .iter()
            .any(|n| n.index == from && n.needs_resync)
    }

    /// `e_i(t)^2` of the last adaptation.
    pub fn squared_error(&self) -> f64 {
        self.last_error_sq
    }

    pub fn counters(&self) -> NodeCounters {
        self.counters
    }

    /// Neighbours (0-based) whose replica waits for a resync.
    pub fn needs_resync(&self) -> impl Iterator<Item = usize> + '_ {
        self.neighbours
            .iter()
            .filter(|n| n.needs_resync)
            .map(|n| n.index)
    }

    /// Makes `self.projection` the one of iteration `t` (kept while `t` stays the same: the
    /// node's own update and its neighbours' updates of a round share it).
    fn refresh_projection(&mut self, t: u64) {
        if self.projection_t != t {
            let rows = self.kind.projection_rows();
            if rows > 0 {
                self.projections.fill_standard(t, rows, self.m, &mut self.g);
                let with_gain = matches!(self.kind, SchemeKind::ReducedDim { .. });
                self.projection
                    .refill(&self.g, rows, self.m, self.projection_std, with_gain);
            }
            self.projection_t = t;
        }
    }

    /// Iteration `t + 1` on the synthetic source: adapts to its next observation and returns
    /// `(seq, payload)` to send.
    pub fn adapt_and_encode(&mut self) -> (u64, Payload) {
        let t = self.t + 1;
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
        let e = adapt(&self.w, &self.u, d, self.mu, &mut self.phi);
        self.last_error_sq = e * e;
        let mut payload = Payload::Nothing;
        self.refresh_projection(t);
        self.encoder
            .encode(&self.phi, &self.projection, &mut payload);
        // our own copy of what every neighbour now holds of us
        let _ = self.own_replica.apply(&payload, &self.projection);
        self.counters.payload_bits_sent += payload.bits();
        (t, payload)
    }

    /// Applies update `seq` of neighbour `from` (0-based) to its replica, in sequence order.
    pub fn receive(
        &mut self,
        from: usize,
        seq: u64,
        payload: &Payload,
    ) -> Result<(), ReceiveError> {
        let pos = self
            .neighbours
            .iter()
            .position(|n| n.index == from)
            .ok_or(ReceiveError::NotANeighbour(from))?;
        let expected = self.neighbours[pos].applied + 1;
        if seq < expected {
            return Err(ReceiveError::Stale {
                from,
                expected,
                got: seq,
            });
        }
        if seq > expected || self.neighbours[pos].needs_resync {
            let n = &mut self.neighbours[pos];
            if !n.needs_resync {
                n.needs_resync = true;
                self.counters.updates_dropped += seq - expected;
            }
            return Err(ReceiveError::Gap {
                from,
                expected,
                got: seq,
            });
        }
        self.refresh_projection(seq);
        let n = &mut self.neighbours[pos];
        match n.replica.apply(payload, &self.projection) {
            Ok(()) => {
                n.applied = seq;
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

    /// `(seq, replica)`: what every neighbour holds of this node after its last update.
    pub fn snapshot(&self) -> (u64, Vec<f64>) {
        (self.t, self.own_replica.estimate().to_vec())
    }

    /// Replaces the replica of neighbour `from` by its snapshot `(seq, replica)`.
    pub fn apply_snapshot(
        &mut self,
        from: usize,
        seq: u64,
        replica: &[f64],
    ) -> Result<(), ReceiveError> {
        let n = self
            .neighbours
            .iter_mut()
            .find(|n| n.index == from)
            .ok_or(ReceiveError::NotANeighbour(from))?;
        let refused = if replica.len() != self.m {
            Some(crate::error::DecodeError::WrongDimension {
                expected: self.m,
                got: replica.len(),
            })
        } else if replica.iter().any(|x| !x.is_finite()) {
            Some(crate::error::DecodeError::NotFinite)
        } else {
            None
        };
        if let Some(reason) = refused {
            return Err(ReceiveError::Rejected { from, reason });
        }
        n.replica.set_estimate(replica);
        n.applied = seq;
        n.needs_resync = false;
        self.counters.resyncs += 1;
        Ok(())
    }

    /// Marks neighbour `from` as down (its weight is spread over the live ones) or back up.
    pub fn set_live(&mut self, from: usize, live: bool) {
        if let Some(n) = self.neighbours.iter_mut().find(|n| n.index == from) {
            n.live = live;
        }
    }

    /// Whether neighbour `from` is counted as live.
    pub fn is_live(&self, from: usize) -> bool {
        self.neighbours.iter().any(|n| n.index == from && n.live)
    }

    /// Neighbour `from` restarted: it counts its iterations from 1 again and its replica
    /// started from zero. Forget what we had of it and expect its updates from 1 on (or the
    /// next snapshot, whatever its `seq`).
    pub fn rejoin(&mut self, from: usize) {
        if let Some(n) = self.neighbours.iter_mut().find(|n| n.index == from) {
            n.replica.set_estimate(&self.kind.initial_replica(self.m));
            n.applied = 0;
            n.needs_resync = false;
        }
    }

    /// The combination step of the current iteration: `w_i` from `phi_i` and the replicas of
    /// the live neighbours. With every neighbour live the weights are exactly the
    /// configuration's; otherwise they are renormalized to sum to one over the live ones.
    pub fn combine(&mut self) {
        let all_live = self.neighbours.iter().all(|n| n.live);
        let live_sum: f64 = self.self_weight
            + self
                .neighbours
                .iter()
                .filter(|n| n.live)
                .map(|n| n.weight)
                .sum::<f64>();
        let scale = if all_live || live_sum <= 0.0 {
            1.0
        } else {
            1.0 / live_sum
        };
        let neighbours = self
            .neighbours
            .iter()
            .filter(|n| n.live)
            .map(|n| (n.weight * scale, n.replica.estimate()));
        combine(
            self.kind,
            self.self_weight * scale,
            &self.phi,
            neighbours,
            &mut self.w,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::Trial;

    /// Runs the nodes of `scheme` in lockstep for `iterations`, delivering `deliver(t, from, to)`.
    #[allow(clippy::needless_range_loop)] // nodes address each other by index
    fn lockstep(
        scenario: &Scenario,
        scheme: usize,
        seed: u64,
        iterations: u64,
        mut deliver: impl FnMut(u64, usize, usize) -> bool,
    ) -> Vec<NodeCore> {
        let n = scenario.nodes();
        let mut nodes: Vec<NodeCore> = (0..n)
            .map(|k| NodeCore::new(scenario, scheme, k, seed))
            .collect();
        for t in 1..=iterations {
            let sent: Vec<(u64, Payload)> =
                nodes.iter_mut().map(NodeCore::adapt_and_encode).collect();
            for to in 0..n {
                for from in scenario.topology.neighbours(to).to_vec() {
                    if deliver(t, from, to) {
                        let (seq, payload) = &sent[from];
                        let _ = nodes[to].receive(from, *seq, payload);
                    }
                }
            }
            // resync every replica that fell behind, from its sender's snapshot
            for to in 0..n {
                let behind: Vec<usize> = nodes[to].needs_resync().collect();
                for from in behind {
                    let (seq, replica) = nodes[from].snapshot();
                    nodes[to].apply_snapshot(from, seq, &replica).unwrap();
                }
            }
            nodes.iter_mut().for_each(NodeCore::combine);
        }
        nodes
    }

    /// A lockstep network of nodes reproduces the simulator's trial exactly, every scheme.
    #[test]
    fn lockstep_nodes_equal_the_simulator() {
        let mut scenario = Scenario::paper_fig3();
        scenario
            .schemes
            .extend(Scenario::paper_fig4().schemes.into_iter().skip(2));
        let seed = 21;
        let iterations = 200;
        let mut trial = Trial::new(&scenario, seed);
        let mut msd = vec![0.0; scenario.schemes.len()];
        for _ in 0..iterations {
            trial.step(&mut msd);
        }
        for (s, spec) in scenario.schemes.iter().enumerate() {
            let nodes = lockstep(&scenario, s, seed, iterations, |_, _, _| true);
            for node in &nodes {
                assert_eq!(
                    node.estimate(),
                    trial.network(s).estimate(node.index()),
                    "{} node {}",
                    spec.label,
                    node.index() + 1
                );
            }
        }
    }

    /// Lost updates mark the replica for resync; after the resync it equals the sender's.
    #[test]
    fn lost_updates_resync_to_the_exact_replica() {
        let scenario = Scenario::paper_fig3();
        for s in [2, 3, 4] {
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
                    assert_eq!(n.replica.estimate(), &theirs[..]);
                }
                assert!(node.msd().is_some_and(f64::is_finite));
            }
        }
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

    /// A node whose neighbour is down combines with the weights renormalized over the live
    /// ones, and with the exact configured weights again once it is back.
    #[test]
    fn dead_neighbour_is_renormalized_away() {
        let scenario = Scenario::paper_fig3();
        let full = 1;
        let nodes = lockstep(&scenario, full, 9, 150, |_, _, _| true);
        let mut node = nodes[0].clone(); // node 1: neighbours 2 and 3
        let exact = node.estimate().to_vec();
        node.set_live(1, false);
        node.combine();
        let l11 = scenario.weights.self_weight(0);
        let l13 = scenario.weights.matrix()[(0, 2)];
        let a3 = node
            .neighbours
            .iter()
            .find(|n| n.index == 2)
            .unwrap()
            .replica
            .estimate()
            .to_vec();
        for ((w, phi), a) in node.estimate().iter().zip(&node.phi).zip(&a3) {
            let want = (l11 * phi + l13 * a) / (l11 + l13);
            assert!((w - want).abs() < 1e-12, "{w} vs {want}");
        }
        node.set_live(1, true);
        node.combine();
        assert_eq!(node.estimate(), &exact[..]);
    }
}
