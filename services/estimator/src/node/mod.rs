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
//!
//! **Held updates.** A `batched-single-bit` node sends only at the ends of its batches (its
//! iterations `t` with `B | t`, [`SchemeKind::sends_at`]); in between its payload is
//! [held](crate::scheme::Payload::is_held), nothing goes on the wire and its replica (own and
//! neighbours') does not move. A batch carries the bits of the iterations since the last one,
//! so a receiver takes an update as the next one when the iterations it skipped are ones its
//! sender's scheme sends nothing at ([`SchemeKind::sends_in`] is zero); a lost batch is a gap
//! like any other.
//! A lockstep round waits only for the neighbours whose update is due
//! ([`NodeCore::expects_update`]). Snapshots are taken at every iteration (the replica as of
//! the last batch), so a resync at any round is exact. Across a version change a receiver
//! cannot tell where in the skipped iterations its sender switched, so there a skipped
//! iteration is a gap (switching out of a batched scheme mid-batch costs one resync per
//! neighbour; the held bits are dropped, at the sender too).
//!
//! The neighbours are always the topology's neighbours, whatever the scheme: under
//! `no-cooperation` they send [`Payload::Nothing`](crate::scheme::Payload::Nothing) (which
//! their replicas accept and ignore) and the node combines with weight 1 on itself
//! (`w_i = phi_i`).
//!
//! # Reconfiguration
//!
//! A network's configuration (scheme and compression level, `mu`, `sigma`, projection std,
//! combination weights) changes at runtime as numbered versions ([`NodeParams`]); version 0 is
//! the scenario's scheme the node was built with. A node learns versions with
//! [`add_config`](NodeCore::add_config) (it keeps the newest [`CONFIG_HISTORY`]) and switches to
//! one with [`switch_to`](NodeCore::switch_to) at an iteration boundary of its own (after a
//! [`combine`](NodeCore::combine), before the next `adapt_and_encode`). From then on it adapts
//! with its new `mu`, encodes with the new scheme and its new `sigma`, and combines with its row
//! of the new weights. Every update it sends belongs to [`config_version`](NodeCore::config_version)
//! (the shell puts it on the wire).
//!
//! Each neighbour's replica has a version too: the version of the last update (or snapshot)
//! applied to it. [`receive_at`](NodeCore::receive_at) decodes an update with the scheme and
//! the sender's `sigma` and projection std of *that update's* version; the first update of a
//! newer version switches the replica to it first, exactly as the sender switched its own
//! replica. An update of a version the node does not know is refused with
//! [`ReceiveError::UnknownVersion`] and changes nothing (the shell holds it until the config
//! arrives); one of a version older than the replica's is refused as [`ReceiveError::Stale`].
//!
//! **Continuity rule** (the same function runs at the sender's switch and at every receiver's,
//! on the same bits, so all replicas of a node stay identical): a replica switching from kind
//! `old` to kind `new` starts from what every neighbour holds of the node at the switch
//! boundary, `a` (the old replica's estimate: for `full` the last `phi`; for `no-cooperation`
//! the value it was frozen at when it was entered, zeros if it ran `no-cooperation` from the
//! start, since `no-cooperation` updates change nothing), and
//! * if no update was sent yet (sender at iteration 0; receiver with nothing applied), the new
//!   kind's [`initial replica`](SchemeKind::initial_replica), whatever `a` is;
//! * else if `new == old` (only `mu`, `sigma`, std or weights change), `a` unchanged;
//! * else if `new` is `single-bit-projection` (unit replicas), `a / ||a||`, or the initial
//!   replica (first basis vector) when `||a||` is zero or not finite;
//! * else `a` itself (out of `single-bit-projection` that is the unit direction, which the new
//!   scheme then pulls to scale).
//!
//! The `single-bit-sign` encoder keeps its own copy of the replica: it is set to the same start.
//! Several switches at one boundary act as one switch from the boundary's state to the last.
//!
//! **Transitional combination.** Neighbours switch at their own boundaries, so for a while the
//! replicas a node holds can be of different schemes. The combination uses the node's own
//! current weights and kind (`no-cooperation`: `w_i = phi_i`), and each replica contributes its
//! reconstruction of `phi_k`: `a_k` itself, or `||phi_i|| a_k` for a `single-bit-projection`
//! replica (a unit vector, scaled as in [`combine`](crate::scheme::combine)); a replica still in
//! `no-cooperation` holds no current estimate and is left out like a dead neighbour (weights
//! renormalized over the rest). With every replica in the node's own kind this is exactly
//! [`scheme::combine`](crate::scheme::combine). Every term is finite, so nothing turns NaN.
//!
//! **Starting at a version.** A node (re)started while the network runs version `V` is built
//! with [`NodeCore::new`], then `add_config(V)` and `switch_to(V)` before its first iteration:
//! at iteration 0 the continuity rule gives the initial replica of `V`'s scheme, which is what
//! its neighbours start from after [`rejoin`](NodeCore::rejoin) (a rejoined replica accepts the
//! first update or snapshot of any known version).

// One idea per file (mod.rs: the node's state, its construction and the plain accessors):
// * `version`: configuration versions (NodeParams, Version, CONFIG_HISTORY), adding and
//   switching (ReconfigureError, the switch boundary);
// * `replica`: what a node holds of each neighbour (Neighbour, its replica and liveness) and
//   the continuity rule a replica switches by (Target, carried_replica, decoder_at);
// * `projections`: the cache of the iterations' projections (ProjectionCache);
// * `step`: the node's own iteration: adapt to an observation, encode what goes out;
// * `receive`: taking neighbours' updates in sequence order (ReceiveError, Delivered);
// * `resync`: snapshots served and applied, and recovery after refusals;
// * `combine`: the combination step, plain and resilient (exclusion of the worst);
// * `counters`: what the node reports (NodeCounters);
// * `tests`: the lockstep harness and the tests of the whole node against the simulator.

mod combine;
mod counters;
mod projections;
mod receive;
mod replica;
mod resync;
mod step;
#[cfg(test)]
mod tests;
mod version;

pub use counters::NodeCounters;
pub use receive::{Delivered, ReceiveError};
pub use version::{CONFIG_HISTORY, NodeParams, ReconfigureError};

use crate::attack::{Attack, Attacker};
use crate::data::{NodeSource, TargetWalk, TrialDraw};
use crate::error::ConfigError;
use crate::limits::InputLimits;
use crate::resilience::NeighbourCosts;
use crate::scenario::Scenario;
use crate::scheme::{Decoder, Encoder, SchemeKind, squared_distance};
use projections::ProjectionCache;
use replica::Neighbour;
use version::{Boundary, Version};

/// One node of a network running one scheme at a time (see the module docs for switching).
#[derive(Debug, Clone)]
pub struct NodeCore {
    index: usize,
    nodes: usize,
    m: usize,
    /// The node's own current configuration.
    current: Version,
    /// Known versions, ascending, at most [`CONFIG_HISTORY`].
    history: Vec<Version>,
    boundary: Option<Boundary>,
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
    /// `w_o(t)` of the synthetic source when it drifts.
    walk: TargetWalk,
    projections: ProjectionCache,
    t: u64,
    /// The iteration the node started after (0, or the round it joined a running lockstep
    /// network at, [`start_at`](Self::start_at)): at `t == started_at` it has sent nothing.
    started_at: u64,
    last_error_sq: f64,
    /// The observation of the current iteration (the resilient combination scores on it).
    last_d: f64,
    /// The resilient combination's costs (the last slot: the node's own estimate), while the
    /// current version has it on, and the slots it left out at the last combination.
    costs: Option<NeighbourCosts>,
    excluded: Vec<usize>,
    scored: Vec<f64>,
    /// Red-team runs only ([`compromise`](Self::compromise)): what this node broadcasts
    /// instead of its honest estimate.
    attacker: Option<Attacker>,
    lie: Vec<f64>,
    counters: NodeCounters,
    limits: InputLimits,
}

impl NodeCore {
    /// Node `index` (0-based) of `scenario`'s scheme `scheme`, in the trial with seed `seed`.
    /// That scheme is configuration version 0.
    pub fn new(scenario: &Scenario, scheme: usize, index: usize, seed: u64) -> Self {
        let spec = &scenario.schemes[scheme];
        let m = scenario.dimension();
        let kind = spec.kind;
        let draw: TrialDraw = scenario.data.draw_trial(scenario.nodes(), seed);
        let slots = scenario.topology.neighbours(index);
        let current = Version::of(
            index,
            slots,
            m,
            0,
            kind,
            &spec.mu,
            &spec.sigma,
            spec.projection_std,
            &scenario.weights,
            spec.resilience,
        )
        .expect("a checked scenario fits its own nodes");
        let neighbours = slots
            .iter()
            .zip(&current.neighbours)
            .map(|(&k, &(weight, sigma))| Neighbour {
                index: k,
                weight,
                replica: Decoder::new(kind, m, sigma),
                version: 0,
                projection_std: spec.projection_std,
                any_version: false,
                applied: 0,
                live: true,
                needs_resync: false,
                refused_run: 0,
            })
            .collect();
        Self {
            index,
            nodes: scenario.nodes(),
            m,
            encoder: Encoder::new(kind, m, current.sigma),
            own_replica: Decoder::new(kind, m, current.sigma),
            history: vec![current.clone()],
            current,
            boundary: None,
            w: vec![0.0; m],
            phi: vec![0.0; m],
            u: vec![0.0; m],
            neighbours,
            source: NodeSource::new(seed, index, &scenario.data, draw.noise_variance[index]),
            walk: scenario.data.walk(seed, &draw.target),
            target: Some(draw.target),
            projections: ProjectionCache::new(seed),
            t: 0,
            started_at: 0,
            last_error_sq: 0.0,
            last_d: 0.0,
            costs: None,
            excluded: Vec::new(),
            scored: Vec::new(),
            attacker: None,
            lie: vec![0.0; m],
            counters: NodeCounters::default(),
            limits: InputLimits::default(),
        }
    }

    /// Red-team runs: makes this node one of `attack`'s compromised nodes under the trial seed
    /// `seed` if `attack` names it (a liar broadcasts its lie through its encoder from
    /// `attack.start` on; a `sensor` node's observations get noisier). Returns whether it
    /// does. `falsify` toward `-w_o` needs a node that knows `w_o` (the synthetic source).
    pub fn compromise(&mut self, attack: &Attack, seed: u64) -> Result<bool, ConfigError> {
        if !attack.attacks(self.index) {
            return Ok(false);
        }
        if attack.model == crate::attack::AttackModel::Falsify
            && attack.target.is_none()
            && self.target.is_none()
        {
            return Err(ConfigError::out_of_range(
                "attack.target",
                "given for a falsify attacker that does not know w_o (external data)",
                "none",
            ));
        }
        self.attacker = attack.attacker(seed, self.index);
        if let Some((start, factor)) = attack.sensor(self.index) {
            self.source.corrupt(start, factor);
        }
        Ok(true)
    }

    /// Whether this node runs an attack ([`compromise`](Self::compromise)).
    pub fn is_compromised(&self) -> bool {
        self.attacker.is_some() || self.source.is_corrupted()
    }

    /// The bounds on what this node accepts from its neighbours (default:
    /// [`InputLimits::default`]).
    pub fn set_limits(&mut self, limits: InputLimits) {
        self.limits = limits;
    }

    pub fn limits(&self) -> &InputLimits {
        &self.limits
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

    /// The scheme of the node's current configuration.
    pub fn kind(&self) -> SchemeKind {
        self.current.kind
    }

    /// Whether this node exchanges anything with its neighbours (not `no-cooperation`).
    pub fn cooperates(&self) -> bool {
        self.current.kind.cooperates()
    }

    /// Whether the replicas of this scheme carry state between updates, so that a lost update
    /// leaves them wrong until a resync (every scheme but `full` and `no-cooperation`).
    pub fn stateful(&self) -> bool {
        !matches!(
            self.current.kind,
            SchemeKind::Full | SchemeKind::NoCooperation
        )
    }

    /// `e_i(t)^2` of the last adaptation.
    pub fn squared_error(&self) -> f64 {
        self.last_error_sq
    }

    pub fn counters(&self) -> NodeCounters {
        self.counters
    }
}
