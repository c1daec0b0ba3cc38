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
//! [held](Payload::is_held), nothing goes on the wire and its replica (own and neighbours')
//! does not move. A batch carries the bits of the iterations since the last one, so a receiver
//! takes an update as the next one when the iterations it skipped are ones its sender's scheme
//! sends nothing at ([`SchemeKind::sends_in`] is zero); a lost batch is a gap like any other.
//! A lockstep round waits only for the neighbours whose update is due
//! ([`NodeCore::expects_update`]). Snapshots are taken at every iteration (the replica as of
//! the last batch), so a resync at any round is exact. Across a version change a receiver
//! cannot tell where in the skipped iterations its sender switched, so there a skipped
//! iteration is a gap (switching out of a batched scheme mid-batch costs one resync per
//! neighbour; the held bits are dropped, at the sender too).
//!
//! The neighbours are always the topology's neighbours, whatever the scheme: under
//! `no-cooperation` they send [`Payload::Nothing`] (which their replicas accept and ignore) and
//! the node combines with weight 1 on itself (`w_i = phi_i`).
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

use thiserror::Error;

use crate::attack::{Attack, Attacker};
use crate::data::{NodeSource, TargetWalk, TrialDraw};
use crate::error::ConfigError;
use crate::limits::{InputLimits, RECOVER_AFTER};
use crate::projection::{Projection, ProjectionSource};
use crate::resilience::{NeighbourCosts, Resilience};
use crate::scenario::Scenario;
use crate::scheme::{Decoder, Encoder, Payload, SchemeKind, adapt, dot, kernel, squared_distance};
use crate::weights::CombinationWeights;

/// How many configuration versions a node remembers (the newest ones).
pub const CONFIG_HISTORY: usize = 8;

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
    /// far past the last one applied, [`InputLimits`]): refused, counted, nothing changed.
    #[error("update or snapshot {got} from node {from} refused: {why}")]
    Implausible {
        from: usize,
        got: u64,
        why: &'static str,
    },
}

/// Why a configuration was not added or switched to. Nothing changes then.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ReconfigureError {
    #[error("configuration version {0} is not known to this node")]
    UnknownVersion(u64),
    /// Older than the node's current version (switching), or than the oldest it keeps while
    /// its history is full (adding).
    #[error("configuration version {got} is older than version {current}")]
    Older { current: u64, got: u64 },
    #[error("configuration version {0} is already known with other parameters")]
    Conflicting(u64),
    #[error("configuration version {version} does not fit this node: {reason}")]
    Invalid { version: u64, reason: ConfigError },
    /// Further past the newest version known than [`InputLimits::max_version_jump`].
    #[error(
        "configuration version {got} is implausibly far past version {newest} (limit {limit}): refused"
    )]
    Implausible { newest: u64, got: u64, limit: u64 },
}

/// What a node needs of one configuration version: the scheme and, for all `N` nodes, `mu`,
/// `sigma` (a receiver decodes with its *sender's* `sigma`) and the combination weights (the
/// node takes its row).
#[derive(Debug, Clone, PartialEq)]
pub struct NodeParams {
    version: u64,
    kind: SchemeKind,
    mu: Vec<f64>,
    sigma: Vec<f64>,
    projection_std: f64,
    weights: CombinationWeights,
    /// The resilient combination (off unless set with [`with_resilience`](Self::with_resilience)).
    resilience: Resilience,
}

impl NodeParams {
    /// Checks the lengths (`mu` and `sigma` have one value per node of `weights`) and that
    /// `mu`, `sigma` and `projection_std` are positive and finite and `r >= 1`. Whether it fits
    /// a node (node count, `r <= m`, weights inside its graph) is checked by
    /// [`NodeCore::add_config`].
    pub fn new(
        version: u64,
        kind: SchemeKind,
        mu: Vec<f64>,
        sigma: Vec<f64>,
        projection_std: f64,
        weights: CombinationWeights,
    ) -> Result<Self, ConfigError> {
        let n = weights.len();
        ConfigError::check_per_node("mu", &mu, n)?;
        ConfigError::check_per_node("sigma", &sigma, n)?;
        if !(projection_std.is_finite() && projection_std > 0.0) {
            return Err(ConfigError::out_of_range(
                "projection_std",
                "positive and finite",
                projection_std,
            ));
        }
        if kind == (SchemeKind::ReducedDim { r: 0 }) {
            return Err(ConfigError::out_of_range("reduced-dim r", "at least 1", 0));
        }
        Ok(Self {
            version,
            kind,
            mu,
            sigma,
            projection_std,
            weights,
            resilience: Resilience::default(),
        })
    }

    /// The same with the resilient combination `resilience` (checked against each node's
    /// neighbour count by [`NodeCore::add_config`]).
    pub fn with_resilience(mut self, resilience: Resilience) -> Self {
        self.resilience = resilience;
        self
    }

    pub fn resilience(&self) -> Resilience {
        self.resilience
    }

    /// Scheme `scheme` of a checked scenario, with the scenario's weights, as version `version`.
    ///
    /// # Panics
    /// If `scheme` is not an index of `scenario.schemes` (like [`NodeCore::new`]).
    pub fn from_scenario(scenario: &Scenario, scheme: usize, version: u64) -> Self {
        let spec = &scenario.schemes[scheme];
        Self {
            version,
            kind: spec.kind,
            mu: spec.mu.clone(),
            sigma: spec.sigma.clone(),
            projection_std: spec.projection_std,
            weights: scenario.weights.clone(),
            resilience: spec.resilience,
        }
    }

    pub fn version(&self) -> u64 {
        self.version
    }

    pub fn kind(&self) -> SchemeKind {
        self.kind
    }

    pub fn mu(&self) -> &[f64] {
        &self.mu
    }

    pub fn sigma(&self) -> &[f64] {
        &self.sigma
    }

    pub fn projection_std(&self) -> f64 {
        self.projection_std
    }

    pub fn weights(&self) -> &CombinationWeights {
        &self.weights
    }

    /// This version as a [`SchemeSpec`](crate::network::SchemeSpec) (labelled by its scheme),
    /// for the analysis and [`stability::check`](crate::stability::check).
    pub fn spec(&self) -> crate::network::SchemeSpec {
        crate::network::SchemeSpec {
            label: self.kind.to_string(),
            kind: self.kind,
            mu: self.mu.clone(),
            sigma: self.sigma.clone(),
            projection_std: self.projection_std,
            resilience: self.resilience,
        }
    }
}

/// One version as one node uses it (its own values and, per neighbour slot, `lambda_ik` and
/// the neighbour's `sigma_k`): `O(degree)`, whatever `N`.
#[derive(Debug, Clone, PartialEq)]
struct Version {
    version: u64,
    kind: SchemeKind,
    projection_std: f64,
    mu: f64,
    sigma: f64,
    self_weight: f64,
    /// `(lambda_ik, sigma_k)` per neighbour slot.
    neighbours: Vec<(f64, f64)>,
    resilience: Resilience,
}

impl Version {
    /// Node `index`'s share of a version, for its neighbours `slots` (sorted).
    #[allow(clippy::too_many_arguments)] // the pieces of a NodeParams or a SchemeSpec
    fn of(
        index: usize,
        slots: &[usize],
        m: usize,
        version: u64,
        kind: SchemeKind,
        mu: &[f64],
        sigma: &[f64],
        projection_std: f64,
        weights: &CombinationWeights,
        resilience: Resilience,
    ) -> Result<Self, ConfigError> {
        let n = weights.len();
        if index >= n {
            return Err(ConfigError::WrongLength {
                what: "combination matrix".into(),
                expected: index + 1,
                got: n,
            });
        }
        for (what, values) in [("mu", mu), ("sigma", sigma)] {
            if values.len() != n {
                return Err(ConfigError::WrongLength {
                    what: what.to_string(),
                    expected: n,
                    got: values.len(),
                });
            }
        }
        kind.check(m)?;
        if let Some(&(k, value)) = weights
            .neighbour_weights(index)
            .iter()
            .find(|(k, _)| slots.binary_search(k).is_err())
        {
            return Err(ConfigError::WeightOutsideGraph {
                row: index + 1,
                col: k + 1,
                value,
            });
        }
        if let Some(&k) = slots.iter().find(|&&k| k >= n) {
            return Err(ConfigError::WrongLength {
                what: "combination matrix".into(),
                expected: k + 1,
                got: n,
            });
        }
        let dense = weights.matrix();
        Ok(Self {
            version,
            kind,
            projection_std,
            mu: mu[index],
            sigma: sigma[index],
            self_weight: weights.self_weight(index),
            neighbours: slots
                .iter()
                .map(|&k| (dense[(index, k)], sigma[k]))
                .collect(),
            resilience,
        })
    }
}

/// What a replica switches to: a version's scheme with its sender's `sigma` and the std.
#[derive(Debug, Clone, Copy)]
struct Target {
    kind: SchemeKind,
    sigma: f64,
    projection_std: f64,
}

/// The continuity rule (module docs): where a replica of kind `old` holding `held` starts
/// under kind `new`; `fresh`: no update sent (applied) yet.
fn carried_replica(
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
fn decoder_at(target: Target, m: usize, start: &[f64]) -> Decoder {
    let mut d = Decoder::new(target.kind, m, target.sigma);
    d.set_estimate(start);
    d
}

/// What a node knows of one neighbour.
#[derive(Debug, Clone)]
struct Neighbour {
    /// 0-based index.
    index: usize,
    /// `lambda_ik` under the node's own current version (0: not combined).
    weight: f64,
    replica: Decoder,
    /// The configuration version of the replica (of the last update or snapshot applied).
    version: u64,
    /// The projection std of that version.
    projection_std: f64,
    /// After a rejoin: the next update or snapshot may be of any known version.
    any_version: bool,
    /// Sequence number of the last update applied (0: none yet).
    applied: u64,
    live: bool,
    needs_resync: bool,
    /// Updates and snapshots refused in a row as stale or implausible ([`RECOVER_AFTER`]).
    refused_run: u32,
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

/// Counters a node reports in its telemetry.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NodeCounters {
    pub payload_bits_sent: u64,
    /// Updates that go on the wire: one per iteration, except that `batched-single-bit` holds
    /// its bits between batches ([`Payload::is_held`]).
    pub updates_sent: u64,
    pub updates_received: u64,
    pub updates_dropped: u64,
    pub updates_rejected: u64,
    pub resyncs: u64,
    /// Updates and snapshots refused as implausible ([`InputLimits`]): also counted in
    /// `updates_rejected`.
    pub implausible: u64,
    /// Replicas that started over after [`RECOVER_AFTER`] refusals in a row.
    pub recoveries: u64,
    /// Replicas replaced by a keyframe that differed from them ([`Delivered::Repaired`]).
    pub repairs: u64,
    /// Neighbours left out of a combination by the resilient combination, summed over
    /// iterations (one per neighbour and iteration).
    pub exclusions: u64,
}

/// Which projection a cache slot holds: everything that shapes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct ProjectionKey {
    t: u64,
    rows: usize,
    std_bits: u64,
    with_gain: bool,
}

/// The projections of the iterations a node is handling, keyed on `(t, rows, std, gain)`: the
/// node's own update and its neighbours' updates of a round share one, and while versions
/// differ (a neighbour still on another scheme or std) the second slot holds the other.
#[derive(Debug, Clone)]
struct ProjectionCache {
    source: ProjectionSource,
    g: Vec<f64>,
    none: Projection,
    slots: [(Option<ProjectionKey>, Projection); 2],
    recent: usize,
}

impl ProjectionCache {
    fn new(seed: u64) -> Self {
        Self {
            source: ProjectionSource::new(seed),
            g: Vec::new(),
            none: Projection::none(),
            slots: [(None, Projection::none()), (None, Projection::none())],
            recent: 0,
        }
    }

    /// The projection of iteration `t` for `kind` with entries of std `std`.
    fn get(&mut self, t: u64, kind: SchemeKind, std: f64, m: usize) -> &Projection {
        let rows = kind.projection_rows();
        if rows == 0 {
            self.none.set_iteration(t);
            return &self.none;
        }
        let key = Some(ProjectionKey {
            t,
            rows,
            std_bits: std.to_bits(),
            with_gain: matches!(kind, SchemeKind::ReducedDim { .. }),
        });
        let slot = if self.slots[self.recent].0 == key {
            self.recent
        } else if self.slots[1 - self.recent].0 == key {
            1 - self.recent
        } else {
            let victim = 1 - self.recent;
            self.source.fill_standard(t, rows, m, &mut self.g);
            let with_gain = matches!(kind, SchemeKind::ReducedDim { .. });
            self.slots[victim]
                .1
                .refill(&self.g, rows, m, std, with_gain);
            self.slots[victim].1.set_iteration(t);
            self.slots[victim].0 = key;
            victim
        };
        self.recent = slot;
        &self.slots[slot].1
    }
}

/// The state every neighbour holds of this node at the boundary after iteration `t`, kept while
/// the node switches at that boundary (several switches act as one).
#[derive(Debug, Clone)]
struct Boundary {
    t: u64,
    kind: SchemeKind,
    held: Vec<f64>,
}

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

    /// The neighbours (0-based ids) the last combination left out.
    pub fn excluded(&self) -> impl Iterator<Item = usize> + '_ {
        self.excluded.iter().map(|&j| self.neighbours[j].index)
    }

    /// The current version's resilient combination.
    pub fn resilience(&self) -> Resilience {
        self.current.resilience
    }

    /// The bounds on what this node accepts from its neighbours (default:
    /// [`InputLimits::default`]).
    pub fn set_limits(&mut self, limits: InputLimits) {
        self.limits = limits;
    }

    pub fn limits(&self) -> &InputLimits {
        &self.limits
    }

    /// The newest configuration version this node knows.
    pub fn newest_version(&self) -> u64 {
        self.history.last().map_or(self.current.version, |v| {
            v.version.max(self.current.version)
        })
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

    /// The node's own current configuration version: the one its next updates belong to.
    pub fn config_version(&self) -> u64 {
        self.current.version
    }

    /// Whether the node knows configuration `version` (can decode updates of it, switch to it).
    pub fn knows_version(&self, version: u64) -> bool {
        self.version(version).is_some()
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

    fn neighbour(&self, from: usize) -> Option<&Neighbour> {
        self.neighbours.iter().find(|n| n.index == from)
    }

    fn slot(&self, from: usize) -> Option<usize> {
        self.neighbours.iter().position(|n| n.index == from)
    }

    fn version(&self, version: u64) -> Option<&Version> {
        if self.current.version == version {
            return Some(&self.current);
        }
        self.history.iter().find(|v| v.version == version)
    }

    /// Remembers configuration `params` (for switching to it and for decoding neighbours'
    /// updates of it). Adding a known version again with the same parameters does nothing;
    /// versions may arrive out of order; only the newest [`CONFIG_HISTORY`] are kept (the
    /// node's current one is kept regardless). Refuses, changing nothing, a version known with
    /// other parameters or one that does not fit this node: another node count, `r > m`,
    /// weights on links the node does not have.
    pub fn add_config(&mut self, params: &NodeParams) -> Result<(), ReconfigureError> {
        let invalid = |reason| ReconfigureError::Invalid {
            version: params.version,
            reason,
        };
        let newest = self.newest_version();
        if !self.limits.version_ok(newest, params.version) {
            return Err(ReconfigureError::Implausible {
                newest,
                got: params.version,
                limit: self.limits.max_version_jump,
            });
        }
        if params.weights.len() != self.nodes {
            return Err(invalid(ConfigError::WrongLength {
                what: "combination matrix".into(),
                expected: self.nodes,
                got: params.weights.len(),
            }));
        }
        let slots: Vec<usize> = self.neighbours.iter().map(|n| n.index).collect();
        // a scenario checks F against its honest nodes only; a configuration from the
        // network is checked by every node against its own neighbours
        params
            .resilience
            .check([(self.index, slots.len())])
            .map_err(|e| {
                invalid(ConfigError::Resilience {
                    label: params.kind.to_string(),
                    reason: e.to_string(),
                })
            })?;
        let version = Version::of(
            self.index,
            &slots,
            self.m,
            params.version,
            params.kind,
            &params.mu,
            &params.sigma,
            params.projection_std,
            &params.weights,
            params.resilience,
        )
        .map_err(invalid)?;
        if let Some(known) = self.version(params.version) {
            return if *known == version {
                Ok(())
            } else {
                Err(ReconfigureError::Conflicting(params.version))
            };
        }
        if self.history.len() >= CONFIG_HISTORY && version.version < self.history[0].version {
            return Err(ReconfigureError::Older {
                current: self.history[0].version,
                got: version.version,
            });
        }
        let at = self
            .history
            .partition_point(|v| v.version < version.version);
        self.history.insert(at, version);
        if self.history.len() > CONFIG_HISTORY {
            self.history.remove(0);
        }
        Ok(())
    }

    /// Switches the node to configuration `version` at its iteration boundary (before the
    /// next `adapt_and_encode`): its `mu`, weights, encoder and own replica (by the continuity
    /// rule of the module docs). The current version again is a no-op; an older or unknown one
    /// is refused and changes nothing.
    pub fn switch_to(&mut self, version: u64) -> Result<(), ReconfigureError> {
        let current = self.current.version;
        if version == current {
            return Ok(());
        }
        if version < current {
            return Err(ReconfigureError::Older {
                current,
                got: version,
            });
        }
        let next = self
            .version(version)
            .cloned()
            .ok_or(ReconfigureError::UnknownVersion(version))?;
        // what every neighbour holds of us now (kept over several switches at this boundary)
        if self.boundary.as_ref().is_none_or(|b| b.t != self.t) {
            self.boundary = Some(Boundary {
                t: self.t,
                kind: self.current.kind,
                held: self.own_replica.estimate().to_vec(),
            });
        }
        let boundary = self.boundary.as_ref().expect("just set");
        let start = carried_replica(
            boundary.kind,
            &boundary.held,
            self.t == self.started_at,
            next.kind,
            self.m,
        );
        let target = Target {
            kind: next.kind,
            sigma: next.sigma,
            projection_std: next.projection_std,
        };
        self.own_replica = decoder_at(target, self.m, &start);
        self.encoder = Encoder::new(next.kind, self.m, next.sigma);
        self.encoder.set_replica(&start);
        for (n, &(weight, _)) in self.neighbours.iter_mut().zip(&next.neighbours) {
            n.weight = weight;
        }
        self.current = next;
        Ok(())
    }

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
    fn target(&self, pos: usize, seq: u64, version: u64) -> Result<Option<Target>, ReceiveError> {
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
    fn note_refusal(&mut self, pos: usize) {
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

    /// The scheme of configuration `version`, if this node knows it.
    pub fn version_kind(&self, version: u64) -> Option<SchemeKind> {
        self.version(version).map(|v| v.kind)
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

    /// The iteration the node started after: 0, or the round it joined a running lockstep
    /// network at ([`start_at`](Self::start_at)); it ran `iteration() - started_at()`
    /// iterations.
    pub fn started_at(&self) -> u64 {
        self.started_at
    }

    /// The combination step of the current iteration: `w_i` from `phi_i` and the replicas of
    /// the live neighbours. With every neighbour live the weights are exactly the
    /// configuration's; otherwise they are renormalized to sum to one over the live ones.
    /// While neighbours' replicas are in other schemes than the node's, see the module docs
    /// ("Transitional combination").
    pub fn combine(&mut self) {
        if self.current.kind == SchemeKind::NoCooperation {
            self.w.copy_from_slice(&self.phi);
            return;
        }
        if self.current.resilience.is_on() {
            self.combine_resilient();
            return;
        }
        self.costs = None;
        self.excluded.clear();
        let weighted = |n: &&Neighbour| n.weight > 0.0;
        let counted = |n: &&Neighbour| n.live && n.replica.kind().cooperates();
        let all_counted = self.neighbours.iter().filter(weighted).all(|n| counted(&n));
        let self_weight = self.current.self_weight;
        let live_sum: f64 = self_weight
            + self
                .neighbours
                .iter()
                .filter(weighted)
                .filter(counted)
                .map(|n| n.weight)
                .sum::<f64>();
        let scale = if all_counted || live_sum <= 0.0 {
            1.0
        } else {
            1.0 / live_sum
        };
        let norm = self.projection_norm();
        let lambda_ii = self_weight * scale;
        self.w
            .iter_mut()
            .zip(&self.phi)
            .for_each(|(wj, pj)| *wj = lambda_ii * *pj);
        for n in self.neighbours.iter().filter(weighted).filter(counted) {
            let s = if n.replica.kind() == SchemeKind::SingleBitProjection {
                norm
            } else {
                1.0
            };
            kernel::axpy::<0, f64>(s * (n.weight * scale), n.replica.estimate(), &mut self.w);
        }
    }

    /// `||phi_i||` when a replica is a `single-bit-projection` unit direction (it is scaled by
    /// it in the combination), 1 otherwise.
    fn projection_norm(&self) -> f64 {
        if self
            .neighbours
            .iter()
            .any(|n| n.replica.kind() == SchemeKind::SingleBitProjection)
        {
            dot(&self.phi, &self.phi).sqrt()
        } else {
            1.0
        }
    }

    /// The resilient combination ([`crate::resilience`]), computed exactly as the simulator's
    /// network computes it: every neighbour's replica and the node's own estimate from before
    /// this iteration are scored on this iteration's sample; the `F` worst live neighbours
    /// among those scoring worse than the node by more than the margin are left out; the
    /// others share the weights renormalized over them.
    fn combine_resilient(&mut self) {
        let Resilience { exclude, window } = self.current.resilience;
        let m = self.m;
        let degree = self.neighbours.len();
        if self
            .costs
            .as_ref()
            .is_none_or(|c| c.window() != window || c.len() != degree + 1)
        {
            self.costs = Some(NeighbourCosts::new(degree + 1, window));
        }
        let norm = self.projection_norm();
        self.scored.clear();
        for n in &self.neighbours {
            let s = if n.replica.kind() == SchemeKind::SingleBitProjection {
                norm
            } else {
                1.0
            };
            self.scored
                .extend(n.replica.estimate().iter().map(|a| s * a));
        }
        self.scored.extend_from_slice(&self.w);
        let Some(costs) = self.costs.as_mut() else {
            return;
        };
        costs.record(&self.u, self.last_d, self.scored.chunks_exact(m));
        let costs: &NeighbourCosts = costs;
        let bar = costs.cost(degree) * self.current.resilience.margin();
        let neighbours = &self.neighbours;
        let usable = |j: usize| {
            let n = &neighbours[j];
            n.weight > 0.0 && n.live && n.replica.kind().cooperates()
        };
        costs.worst(
            exclude,
            |j| j < degree && usable(j) && costs.cost(j) > bar,
            &mut self.excluded,
        );
        self.counters.exclusions += self.excluded.len() as u64;
        let kept = |j: usize| usable(j) && !self.excluded.contains(&j);
        let self_weight = self.current.self_weight;
        let total = self_weight
            + (0..degree)
                .filter(|&j| kept(j))
                .map(|j| neighbours[j].weight)
                .sum::<f64>();
        let lambda_ii = self_weight / total;
        self.w
            .iter_mut()
            .zip(&self.phi)
            .for_each(|(wj, pj)| *wj = lambda_ii * *pj);
        for (j, n) in neighbours.iter().enumerate() {
            if !kept(j) {
                continue;
            }
            let s = if n.replica.kind() == SchemeKind::SingleBitProjection {
                norm
            } else {
                1.0
            };
            kernel::axpy::<0, f64>(s * (n.weight / total), n.replica.estimate(), &mut self.w);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::Trial;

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
            .map(|k| {
                let mut node = NodeCore::new(scenario, scheme, k, seed);
                if let Some(attack) = &scenario.attack {
                    node.compromise(attack, seed).unwrap();
                }
                node
            })
            .collect();
        for t in 1..=iterations {
            let sent: Vec<(u64, Payload)> =
                nodes.iter_mut().map(NodeCore::adapt_and_encode).collect();
            for to in 0..n {
                for from in scenario.topology.neighbours(to).to_vec() {
                    let (seq, payload) = &sent[from];
                    // a held payload does not go on the wire
                    if !payload.is_held() && deliver(t, from, to) {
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
        scenario
            .schemes
            .extend(Scenario::frontier().schemes.into_iter().skip(4));
        scenario.data.drift = 0.01;
        let seed = 21;
        let iterations = 200;
        let mut trial = Trial::new(&scenario, seed);
        trial.run(iterations);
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

    /// The same under every attack model, with the resilient combination on every scheme (and
    /// off on the first four, as a check that the attack alone matches too).
    #[test]
    fn lockstep_nodes_equal_the_simulator_under_attack_and_resilience() {
        use crate::attack::AttackModel;
        let mut scenario = Scenario::resilience();
        let extra: Vec<_> = Scenario::paper_fig3()
            .schemes
            .into_iter()
            .skip(3)
            .chain(Scenario::frontier().schemes.into_iter().skip(4))
            .map(|mut spec| {
                spec.resilience = Resilience {
                    exclude: 1,
                    window: 7,
                };
                spec
            })
            .collect();
        scenario.schemes.extend(extra);
        let seed = 5;
        let iterations = 300;
        let mut excluded = 0;
        for model in AttackModel::ALL {
            let strength = if model == AttackModel::Sensor {
                100.0
            } else {
                0.5
            };
            scenario.attack = Some(Attack::new(&[3], model, 40, strength, None, 7, 6).unwrap());
            let mut trial = Trial::new(&scenario, seed);
            trial.run(iterations);
            for (s, spec) in scenario.schemes.iter().enumerate() {
                let nodes = lockstep(&scenario, s, seed, iterations, |_, _, _| true);
                for node in &nodes {
                    assert_eq!(
                        node.estimate(),
                        trial.network(s).estimate(node.index()),
                        "{model}: {} node {}",
                        spec.label,
                        node.index() + 1
                    );
                    assert_eq!(node.is_compromised(), node.index() == 2);
                    excluded += node.counters().exclusions;
                }
            }
        }
        assert!(excluded > 0, "the resilient combination left someone out");
    }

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

    /// The projection cache serves the node's own and its neighbours' projections of one `t`
    /// by shape and std, whatever the order they are asked in.
    #[test]
    fn projection_cache_keys_on_shape_and_std() {
        let m = 6;
        let direct = |t: u64, kind: SchemeKind, std: f64| {
            let rows = kind.projection_rows();
            let mut g = Vec::new();
            ProjectionSource::new(3).fill_standard(t, rows, m, &mut g);
            let p = Projection::from_standard(
                &g,
                rows,
                m,
                std,
                matches!(kind, SchemeKind::ReducedDim { .. }),
            );
            (p.matrix(), p.gain_matrix())
        };
        let mut cache = ProjectionCache::new(3);
        let asks = [
            (5, SchemeKind::ReducedDim { r: 2 }, 0.5),
            (5, SchemeKind::SingleBitSign, 0.1),
            (5, SchemeKind::ReducedDim { r: 2 }, 0.5),
            (5, SchemeKind::ReducedDim { r: 3 }, 0.5),
            (5, SchemeKind::SingleBitProjection, 0.1),
            (5, SchemeKind::SingleBitSign, 0.5),
            (6, SchemeKind::SingleBitSign, 0.5),
            (5, SchemeKind::ReducedDim { r: 2 }, 0.5),
        ];
        for (t, kind, std) in asks {
            let p = cache.get(t, kind, std, m);
            let want = direct(t, kind, std);
            assert_eq!((p.matrix(), p.gain_matrix()), want, "{t} {kind} {std}");
        }
    }

    /// While neighbours' replicas are in other schemes, each contributes its reconstruction
    /// of `phi_k` (unit single-bit-projection replicas scaled by `||phi_i||`), replicas in
    /// `no-cooperation` are left out with the weights renormalized, and nothing is NaN.
    #[test]
    #[allow(clippy::needless_range_loop)] // the formulas index every vector by j
    fn transitional_combination_mixes_schemes() {
        let scenario = Scenario::paper_fig3();
        let nodes = lockstep(&scenario, 1, 9, 100, |_, _, _| true);
        // node 1 (neighbours 2 and 3) switches to single-bit-projection; its replicas are full
        let mut node = nodes[0].clone();
        node.add_config(&NodeParams::from_scenario(&scenario, 4, 1))
            .unwrap();
        node.switch_to(1).unwrap();
        assert_eq!(node.kind(), SchemeKind::SingleBitProjection);
        node.combine();
        let l11 = scenario.weights.self_weight(0);
        let (l12, l13) = (
            scenario.weights.matrix()[(0, 1)],
            scenario.weights.matrix()[(0, 2)],
        );
        let a2 = node.replica(1).unwrap().to_vec();
        let a3 = node.replica(2).unwrap().to_vec();
        for j in 0..6 {
            let want = l11 * node.phi[j] + l12 * a2[j] + l13 * a3[j];
            assert!((node.estimate()[j] - want).abs() < 1e-12);
        }
        // neighbour 2's replica turns single-bit-projection: a unit vector, scaled
        let unit: Vec<f64> = (0..6).map(|j| if j == 1 { 1.0 } else { 0.0 }).collect();
        let slot = node.slot(1).unwrap();
        node.neighbours[slot].replica = Decoder::new(SchemeKind::SingleBitProjection, 6, 0.5);
        node.neighbours[slot].replica.set_estimate(&unit);
        node.combine();
        let norm = dot(&node.phi, &node.phi).sqrt();
        for j in 0..6 {
            let want = l11 * node.phi[j] + l12 * norm * unit[j] + l13 * a3[j];
            assert!((node.estimate()[j] - want).abs() < 1e-12);
        }
        // neighbour 3's replica in no-cooperation: left out, weights renormalized
        let slot = node.slot(2).unwrap();
        node.neighbours[slot].replica = Decoder::new(SchemeKind::NoCooperation, 6, 0.5);
        node.combine();
        for j in 0..6 {
            let want = (l11 * node.phi[j] + l12 * norm * unit[j]) / (l11 + l12);
            assert!((node.estimate()[j] - want).abs() < 1e-12);
        }
        // a zero phi with unit replicas: finite (zero-scaled), not NaN
        node.phi.iter_mut().for_each(|x| *x = 0.0);
        node.combine();
        assert!(node.estimate().iter().all(|x| x.is_finite()));
    }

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
