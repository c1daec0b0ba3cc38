//! Runtime reconfiguration of `NodeCore`: nodes switch configuration versions at iteration
//! boundaries of their own, updates carry their sender's version, and every receiver's replica
//! of every neighbour stays bit-identical to the sender's own (through scheme changes,
//! staggered switches, late configs, lost updates and resyncs).

use std::collections::{HashMap, VecDeque};

use diffusion_estimator::Scenario;
use diffusion_estimator::error::ConfigError;
use diffusion_estimator::node::{NodeCore, NodeParams, ReceiveError, ReconfigureError};
use diffusion_estimator::scheme::{self, Payload, SchemeKind};
use diffusion_estimator::sim::db;
use diffusion_estimator::weights::{CombinationRule, CombinationWeights};
use proptest::prelude::*;

/// Scheme indices of `paper-fig3`.
const NO_COOPERATION: usize = 0;
const FULL: usize = 1;
const REDUCED_DIM: usize = 2;
const SIGN: usize = 3;
const PROJECTION: usize = 4;

/// `scenario`'s scheme `scheme` as version `version`, with another kind (same mu, sigma, std).
fn params_as(scenario: &Scenario, scheme: usize, version: u64, kind: SchemeKind) -> NodeParams {
    let spec = &scenario.schemes[scheme];
    NodeParams::new(
        version,
        kind,
        spec.mu.clone(),
        spec.sigma.clone(),
        spec.projection_std,
        scenario.weights.clone(),
    )
    .unwrap()
}

/// `(seq, version, payload)` as on the wire.
type Update = (u64, u64, Payload);

/// A switch of node `node` to `params` at the boundary after iteration `boundary`.
#[derive(Debug, Clone)]
struct Switch {
    boundary: u64,
    node: usize,
    params: NodeParams,
}

/// Counts of what the harness checked.
#[derive(Debug, Default)]
struct Checked {
    /// (receiver, neighbour) pairs found in sync and compared bit for bit.
    exact: u64,
    unknown_held: u64,
    gaps: u64,
    resyncs: u64,
}

/// A lockstep network of `NodeCore`s with a switch schedule, delivering updates with their
/// sender's version (unless `lose(t, from, to)`), holding updates of unknown versions in order
/// (as the shell does), resyncing replicas that fell behind from the sender's versioned snapshot.
/// `learn_late`: a node learns a version only when it switches to it itself (so its neighbours'
/// earlier updates of it are unknown for a while); otherwise every node knows every version
/// from the start.
struct Harness {
    scenario: Scenario,
    nodes: Vec<NodeCore>,
    schedule: Vec<Switch>,
    learn_late: bool,
    held: HashMap<(usize, usize), VecDeque<Update>>,
    checked: Checked,
    /// Network MSD (mean over nodes) after each iteration.
    msd: Vec<f64>,
}

impl Harness {
    fn new(
        scenario: &Scenario,
        scheme: usize,
        seed: u64,
        schedule: Vec<Switch>,
        learn_late: bool,
    ) -> Self {
        let n = scenario.nodes();
        let mut nodes: Vec<NodeCore> = (0..n)
            .map(|k| NodeCore::new(scenario, scheme, k, seed))
            .collect();
        if !learn_late {
            let mut all: Vec<&NodeParams> = schedule.iter().map(|s| &s.params).collect();
            all.sort_by_key(|p| p.version());
            for node in &mut nodes {
                for p in &all {
                    node.add_config(p).unwrap();
                }
            }
        }
        Self {
            scenario: scenario.clone(),
            nodes,
            schedule,
            learn_late,
            held: HashMap::new(),
            checked: Checked::default(),
            msd: Vec::new(),
        }
    }

    /// The kind node `k` runs at iteration `t` according to the schedule.
    fn kind_at(&self, initial: SchemeKind, k: usize, t: u64) -> SchemeKind {
        self.schedule
            .iter()
            .filter(|s| s.node == k && s.boundary < t)
            .max_by_key(|s| s.params.version())
            .map_or(initial, |s| s.params.kind())
    }

    /// Applies what is held for `(to, from)`, in order, as far as possible.
    fn drain(&mut self, to: usize, from: usize) {
        let queue = self.held.entry((to, from)).or_default();
        while let Some((seq, version, payload)) = queue.front() {
            match self.nodes[to].receive_at(from, *seq, *version, payload) {
                Ok(()) | Err(ReceiveError::Stale { .. }) => {}
                Err(ReceiveError::Gap { .. }) => self.checked.gaps += 1,
                Err(ReceiveError::UnknownVersion { version: v, .. }) => {
                    assert_eq!(v, *version);
                    assert!(!self.nodes[to].knows_version(v));
                    self.checked.unknown_held += 1;
                    break;
                }
                Err(e) => panic!("node {to} refused update {seq} of node {from}: {e}"),
            }
            queue.pop_front();
        }
    }

    /// One lockstep iteration `t`; `lose(t, from, to)` drops an update.
    fn round(&mut self, t: u64, lose: &mut impl FnMut(u64, usize, usize) -> bool) {
        let n = self.nodes.len();
        let m = self.scenario.dimension();
        // switches at the boundary after iteration t - 1, in version order
        let mut due: Vec<Switch> = self
            .schedule
            .iter()
            .filter(|s| s.boundary == t - 1)
            .cloned()
            .collect();
        due.sort_by_key(|s| s.params.version());
        for s in &due {
            let node = &mut self.nodes[s.node];
            if self.learn_late {
                node.add_config(&s.params).unwrap();
            }
            node.switch_to(s.params.version()).unwrap();
            assert_eq!(node.config_version(), s.params.version());
            assert_eq!(node.kind(), s.params.kind());
        }
        // adapt and encode: payload bits are the kind's
        let sent: Vec<Update> = self
            .nodes
            .iter_mut()
            .map(|node| {
                let bits_before = node.counters().payload_bits_sent;
                let (seq, payload) = node.adapt_and_encode();
                assert_eq!(seq, t);
                assert_eq!(payload.bits(), node.kind().payload_bits(m));
                assert_eq!(payload.scheme_name(), node.kind().name());
                assert_eq!(
                    node.counters().payload_bits_sent - bits_before,
                    payload.bits()
                );
                (seq, node.config_version(), payload)
            })
            .collect();
        // deliver with the sender's version
        for to in 0..n {
            for from in self.scenario.topology.neighbours(to).to_vec() {
                if !lose(t, from, to) {
                    self.held
                        .entry((to, from))
                        .or_default()
                        .push_back(sent[from].clone());
                }
                self.drain(to, from);
            }
        }
        // resync what fell behind (a snapshot of a version not known yet waits)
        for to in 0..n {
            let behind: Vec<usize> = self.nodes[to].needs_resync().collect();
            for from in behind {
                let (seq, version, replica) = self.nodes[from].snapshot_versioned();
                match self.nodes[to].apply_snapshot_at(from, seq, version, &replica) {
                    Ok(()) => self.checked.resyncs += 1,
                    Err(ReceiveError::UnknownVersion { .. }) => {
                        assert!(self.learn_late && !self.nodes[to].knows_version(version))
                    }
                    Err(e) => panic!("node {to} refused the snapshot of node {from}: {e}"),
                }
                self.drain(to, from);
            }
        }
        // every replica in sync equals its sender's own, bit for bit, in the sender's version
        for to in 0..n {
            for &from in self.scenario.topology.neighbours(to) {
                if self.in_sync(to, from) {
                    let node = &self.nodes[to];
                    let (_, version, replica) = self.nodes[from].snapshot_versioned();
                    assert_eq!(
                        node.replica(from).unwrap(),
                        &replica[..],
                        "t {t}: node {to}'s replica of node {from}"
                    );
                    assert_eq!(node.replica_version(from), Some(version));
                    self.checked.exact += 1;
                }
            }
        }
        self.nodes.iter_mut().for_each(NodeCore::combine);
        let msd = self.nodes.iter().map(|x| x.msd().unwrap()).sum::<f64>() / n as f64;
        assert!(msd.is_finite(), "t {t}: MSD {msd}");
        assert!(
            self.nodes
                .iter()
                .all(|x| x.estimate().iter().all(|v| v.is_finite()))
        );
        self.msd.push(msd);
    }

    fn run(&mut self, iterations: u64, mut lose: impl FnMut(u64, usize, usize) -> bool) {
        for t in 1..=iterations {
            self.round(t, &mut lose);
        }
    }

    /// Whether `to`'s replica of `from` has its sender's last update: nothing held, not
    /// behind, and that update not lost (a loss is only noticed at the next update).
    fn in_sync(&self, to: usize, from: usize) -> bool {
        !self.nodes[to].is_behind(from)
            && self.held.get(&(to, from)).is_none_or(VecDeque::is_empty)
            && self.nodes[to].applied(from) == Some(self.nodes[from].iteration())
    }

    /// Every link in sync.
    fn all_in_sync(&self) -> bool {
        (0..self.nodes.len()).all(|to| {
            self.scenario
                .topology
                .neighbours(to)
                .iter()
                .all(|&from| self.in_sync(to, from))
        })
    }

    /// A keyframe on every link whose last update was lost (as the shell's periodic keyframes
    /// repair a loss that no later update reveals).
    fn keyframes(&mut self) {
        for to in 0..self.nodes.len() {
            for from in self.scenario.topology.neighbours(to).to_vec() {
                if !self.in_sync(to, from) {
                    let (seq, version, replica) = self.nodes[from].snapshot_versioned();
                    self.nodes[to]
                        .apply_snapshot_at(from, seq, version, &replica)
                        .unwrap();
                    self.drain(to, from);
                }
            }
        }
    }
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

/// full → reduced-dim r=2 → single-bit-sign → single-bit-projection → full, node `k` switching
/// `3k` iterations after the version's base boundary.
fn staggered_schedule(scenario: &Scenario) -> (Vec<Switch>, Vec<(u64, SchemeKind)>) {
    let versions = [
        (
            200,
            params_as(scenario, REDUCED_DIM, 1, SchemeKind::ReducedDim { r: 2 }),
        ),
        (400, NodeParams::from_scenario(scenario, SIGN, 2)),
        (600, NodeParams::from_scenario(scenario, PROJECTION, 3)),
        (800, NodeParams::from_scenario(scenario, FULL, 4)),
    ];
    let mut schedule = Vec::new();
    for (base, params) in &versions {
        for node in 0..scenario.nodes() {
            schedule.push(Switch {
                boundary: base + 3 * node as u64,
                node,
                params: params.clone(),
            });
        }
    }
    let bases = versions.iter().map(|(b, p)| (*b, p.kind())).collect();
    (schedule, bases)
}

/// The brief's sequence of schemes, staggered by node: every receiver's replica of every
/// neighbour equals the sender's snapshot after every iteration, the payload bits follow the
/// schedule, and after the last switch the network converges to exactly where a network that
/// never switched is (full diffusion forgets its start).
#[test]
fn staggered_scheme_changes_keep_replicas_exact() {
    let scenario = Scenario::paper_fig3();
    let seed = 7;
    let iterations = 1400;
    for learn_late in [false, true] {
        let (schedule, _) = staggered_schedule(&scenario);
        let mut net = Harness::new(&scenario, FULL, seed, schedule, learn_late);
        net.run(iterations, |_, _, _| false);
        let links: u64 = (0..7)
            .map(|k| scenario.topology.neighbours(k).len() as u64)
            .sum();
        if learn_late {
            assert!(net.checked.unknown_held > 0, "{:?}", net.checked);
            assert!(net.checked.exact > 0);
        } else {
            // nothing held, nothing lost: every link compared after every iteration
            assert_eq!(net.checked.exact, links * iterations, "{:?}", net.checked);
            assert_eq!(net.checked.unknown_held, 0);
        }
        assert!(net.all_in_sync());
        // the updates alone kept the replicas exact: nothing lost, nothing resynced
        assert_eq!((net.checked.gaps, net.checked.resyncs), (0, 0));
        for node in &net.nodes {
            assert_eq!(node.config_version(), 4);
            assert_eq!(node.counters().updates_rejected, 0);
            assert_eq!(node.counters().updates_dropped, 0);
        }

        // payload bits per iteration followed the schedule: 384 → 128 → 1 → 1 → 384
        let m = scenario.dimension();
        let initial = SchemeKind::Full;
        for k in 0..7 {
            let bits: u64 = (1..=iterations)
                .map(|t| net.kind_at(initial, k, t).payload_bits(m))
                .sum();
            assert_eq!(net.nodes[k].counters().payload_bits_sent, bits);
        }
        assert_eq!(net.kind_at(initial, 6, 200).payload_bits(m), 6 * 64);
        assert_eq!(net.kind_at(initial, 6, 300).payload_bits(m), 2 * 64);
        assert_eq!(net.kind_at(initial, 6, 500).payload_bits(m), 1);
        assert_eq!(net.kind_at(initial, 6, 700).payload_bits(m), 1);
        assert_eq!(net.kind_at(initial, 6, 900).payload_bits(m), 6 * 64);

        // convergence: far below the start, and the same as a network that never switched
        let start = db(net.msd[0]);
        let end = db(mean(&net.msd[net.msd.len() - 100..]));
        let mut plain = Harness::new(&scenario, FULL, seed, Vec::new(), false);
        plain.run(iterations, |_, _, _| false);
        let plain_end = db(mean(&plain.msd[plain.msd.len() - 100..]));
        println!(
            "learn_late {learn_late}: start {start:.2} dB, end {end:.2} dB, never switched {plain_end:.2} dB"
        );
        assert!(end < start - 20.0, "{end} dB vs start {start} dB");
        assert!((end - plain_end).abs() < 0.01, "{end} dB vs {plain_end} dB");
    }
}

/// Into and out of `no-cooperation`: it sends nothing (0 bits) and combines with itself only;
/// the replicas stay exact through it, with lost updates and resyncs on the way.
#[test]
fn through_no_cooperation_and_back_with_losses() {
    let scenario = Scenario::paper_fig3();
    let mut schedule = Vec::new();
    let versions = [
        (50, NodeParams::from_scenario(&scenario, NO_COOPERATION, 1)),
        (120, NodeParams::from_scenario(&scenario, PROJECTION, 2)),
        (200, NodeParams::from_scenario(&scenario, NO_COOPERATION, 3)),
        (260, NodeParams::from_scenario(&scenario, SIGN, 4)),
        (330, NodeParams::from_scenario(&scenario, FULL, 5)),
    ];
    for (base, params) in &versions {
        for node in 0..7 {
            schedule.push(Switch {
                boundary: base + (node as u64 * 5) % 11,
                node,
                params: params.clone(),
            });
        }
    }
    let mut net = Harness::new(&scenario, SIGN, 3, schedule, false);
    net.run(600, |t, from, to| {
        (t * 13 + from as u64 * 5 + to as u64 * 3).is_multiple_of(9)
    });
    assert!(
        net.checked.gaps > 0 && net.checked.resyncs > 0,
        "{:?}",
        net.checked
    );
    net.keyframes();
    assert!(net.all_in_sync());
    let m = scenario.dimension();
    for k in 0..7 {
        let bits: u64 = (1..=600)
            .map(|t| net.kind_at(SchemeKind::SingleBitSign, k, t).payload_bits(m))
            .sum();
        assert_eq!(net.nodes[k].counters().payload_bits_sent, bits);
    }
    // ends in full diffusion: converged, where a network that ran full all along is
    let start = db(net.msd[0]);
    let end = db(mean(&net.msd[net.msd.len() - 100..]));
    let mut plain = Harness::new(&scenario, FULL, 3, Vec::new(), false);
    plain.run(600, |_, _, _| false);
    let plain_end = db(mean(&plain.msd[plain.msd.len() - 100..]));
    println!("start {start:.2} dB, end {end:.2} dB, full all along {plain_end:.2} dB");
    assert!(end < start - 20.0, "{end} dB vs start {start} dB");
    assert!((end - plain_end).abs() < 0.1, "{end} dB vs {plain_end} dB");
}

/// A small deterministic source for external observations.
struct Data(u64);

impl Data {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}

/// New `mu` and weights take effect at the switch: every estimate equals an independent ATC
/// computation (`phi = w + mu u e`, `w_i = sum_k lambda_ik phi_k`) with the version's values,
/// bit for bit; and the run differs from one that never switched.
#[test]
fn new_mu_and_weights_are_used() {
    let scenario = Scenario::paper_fig3();
    let n = scenario.nodes();
    let m = scenario.dimension();
    let topology = &scenario.topology;
    let uniform = CombinationWeights::new(&CombinationRule::Uniform, topology).unwrap();
    let metropolis = CombinationWeights::new(&CombinationRule::Metropolis, topology).unwrap();
    let v1 = NodeParams::new(
        1,
        SchemeKind::Full,
        vec![0.1; n],
        vec![0.5; n],
        0.5,
        uniform.clone(),
    )
    .unwrap();
    let v2 = NodeParams::new(
        2,
        SchemeKind::Full,
        (0..n).map(|k| 0.05 + 0.02 * k as f64).collect(),
        vec![0.5; n],
        0.5,
        metropolis.clone(),
    )
    .unwrap();
    for w in [&uniform, &metropolis] {
        for i in 0..n {
            let row: f64 =
                w.self_weight(i) + w.neighbour_weights(i).iter().map(|x| x.1).sum::<f64>();
            assert!((row - 1.0).abs() < 1e-12);
        }
    }
    let versions = [NodeParams::from_scenario(&scenario, FULL, 0), v1, v2];
    let switch_at = [0, 60, 120];
    let version_at = |t: u64| switch_at.iter().rposition(|&b| b < t).unwrap();

    let run = |switch: bool| {
        let mut nodes: Vec<NodeCore> = (0..n)
            .map(|k| NodeCore::new(&scenario, FULL, k, 2))
            .collect();
        for node in &mut nodes {
            for p in &versions[1..] {
                node.add_config(p).unwrap();
            }
        }
        let mut data = Data(0x9e37_79b9_7f4a_7c15);
        let target: Vec<f64> = (0..m).map(|_| data.next()).collect();
        let mut w_ref = vec![vec![0.0; m]; n];
        for t in 1..=200u64 {
            let v = if switch { version_at(t) } else { 0 };
            let params = &versions[v];
            for node in &mut nodes {
                node.switch_to(params.version()).unwrap();
            }
            let mut phi = vec![vec![0.0; m]; n];
            for (k, node) in nodes.iter_mut().enumerate() {
                let u: Vec<f64> = (0..m).map(|_| data.next()).collect();
                let d = scheme::dot(&u, &target) + 0.01 * data.next();
                let (seq, payload) = node.adapt_and_encode_with(&u, d).unwrap();
                assert_eq!(seq, t);
                scheme::adapt(&w_ref[k], &u, d, params.mu()[k], &mut phi[k]);
                assert_eq!(payload, Payload::Estimate(phi[k].clone()), "t {t} node {k}");
            }
            for (i, node) in nodes.iter_mut().enumerate() {
                for &k in topology.neighbours(i) {
                    node.receive_at(k, t, params.version(), &Payload::Estimate(phi[k].clone()))
                        .unwrap();
                }
            }
            for (i, node) in nodes.iter_mut().enumerate() {
                node.combine();
                let weights = params.weights();
                let neighbours = weights
                    .neighbour_weights(i)
                    .iter()
                    .map(|&(k, lambda)| (lambda, &phi[k][..]));
                scheme::combine(
                    SchemeKind::Full,
                    weights.self_weight(i),
                    &phi[i],
                    neighbours,
                    &mut w_ref[i],
                );
                assert_eq!(node.estimate(), &w_ref[i][..], "t {t} node {i}");
            }
        }
        nodes
    };
    let switched = run(true);
    let plain = run(false);
    for (a, b) in switched.iter().zip(&plain) {
        assert_eq!(a.config_version(), 2);
        assert_eq!(b.config_version(), 0);
        assert_ne!(a.estimate(), b.estimate());
    }
}

/// Unknown versions change nothing, stale ones are refused, and bad configurations are typed
/// errors.
#[test]
fn unknown_stale_and_bad_versions_are_refused() {
    let scenario = Scenario::paper_fig3();
    let (a, b) = (0, 1); // nodes 1 and 2 are neighbours
    let mut receiver = NodeCore::new(&scenario, SIGN, a, 4);
    let mut sender = NodeCore::new(&scenario, SIGN, b, 4);
    for _ in 0..30 {
        let (seq, payload) = sender.adapt_and_encode();
        receiver.receive_at(b, seq, 0, &payload).unwrap();
        receiver.combine();
    }
    let v1 = params_as(&scenario, REDUCED_DIM, 1, SchemeKind::ReducedDim { r: 3 });
    sender.add_config(&v1).unwrap();
    sender.switch_to(1).unwrap();
    let (seq, payload) = sender.adapt_and_encode();
    assert_eq!(payload.bits(), 3 * 64);

    // unknown: nothing changes (replica, seq, version, counters, resync state)
    let before = (
        receiver.replica(b).unwrap().to_vec(),
        receiver.applied(b),
        receiver.replica_version(b),
        receiver.counters(),
    );
    assert_eq!(
        receiver.receive_at(b, seq, 1, &payload),
        Err(ReceiveError::UnknownVersion {
            from: b,
            version: 1
        })
    );
    let (snap_seq, snap_version, snap) = sender.snapshot_versioned();
    assert_eq!((snap_seq, snap_version), (seq, 1));
    assert_eq!(
        receiver.apply_snapshot_at(b, snap_seq, snap_version, &snap),
        Err(ReceiveError::UnknownVersion {
            from: b,
            version: 1
        })
    );
    let after = (
        receiver.replica(b).unwrap().to_vec(),
        receiver.applied(b),
        receiver.replica_version(b),
        receiver.counters(),
    );
    assert_eq!(before, after);
    assert!(!receiver.is_behind(b));
    assert_eq!(receiver.config_version(), 0);

    // once known, the held update applies and the replica follows the sender
    receiver.add_config(&v1).unwrap();
    receiver.receive_at(b, seq, 1, &payload).unwrap();
    assert_eq!(receiver.replica(b).unwrap(), &sender.snapshot().1[..]);
    assert_eq!(receiver.replica_version(b), Some(1));
    assert_eq!(
        receiver.config_version(),
        0,
        "the receiver switches on its own"
    );
    // `receive` is `receive_at` with the replica's version
    let (seq, payload) = sender.adapt_and_encode();
    receiver.receive(b, seq, &payload).unwrap();
    assert_eq!(receiver.replica(b).unwrap(), &sender.snapshot().1[..]);

    // stale versions: an update or snapshot of version 0 after version 1
    let (seq, payload) = sender.adapt_and_encode();
    assert!(matches!(
        receiver.receive_at(b, seq, 0, &payload),
        Err(ReceiveError::Stale { .. })
    ));
    assert!(matches!(
        receiver.apply_snapshot_at(b, seq, 0, &sender.snapshot().1),
        Err(ReceiveError::Stale { .. })
    ));
    assert!(!receiver.is_behind(b));
    receiver.receive_at(b, seq, 1, &payload).unwrap();
    assert_eq!(receiver.replica(b).unwrap(), &sender.snapshot().1[..]);
    // a payload that does not match its version's scheme is refused (and needs a resync)
    let (seq, _) = sender.adapt_and_encode();
    assert!(matches!(
        receiver.receive_at(b, seq, 1, &Payload::SignBit(true)),
        Err(ReceiveError::Rejected { .. })
    ));
    assert!(receiver.is_behind(b));
    let (s, v, r) = sender.snapshot_versioned();
    receiver.apply_snapshot_at(b, s, v, &r).unwrap();
    assert_eq!(receiver.replica(b).unwrap(), &sender.snapshot().1[..]);

    // switching: unknown, older, same
    assert_eq!(
        sender.switch_to(7),
        Err(ReconfigureError::UnknownVersion(7))
    );
    assert_eq!(
        sender.switch_to(0),
        Err(ReconfigureError::Older { current: 1, got: 0 })
    );
    sender.switch_to(1).unwrap();
    assert_eq!(sender.config_version(), 1);

    // adding: same again is fine, other parameters under a known version are not
    sender.add_config(&v1).unwrap();
    sender
        .add_config(&NodeParams::from_scenario(&scenario, SIGN, 0))
        .unwrap();
    assert_eq!(
        sender.add_config(&NodeParams::from_scenario(&scenario, FULL, 1)),
        Err(ReconfigureError::Conflicting(1))
    );
    // r > m
    assert_eq!(
        sender.add_config(&params_as(
            &scenario,
            REDUCED_DIM,
            2,
            SchemeKind::ReducedDim { r: 7 }
        )),
        Err(ReconfigureError::Invalid {
            version: 2,
            reason: ConfigError::RankOutOfRange { r: 7, m: 6 }
        })
    );
    // another network size
    let small = diffusion_estimator::topology::Topology::from_edges(3, &[[1, 2], [2, 3]]).unwrap();
    let small_weights = CombinationWeights::new(&CombinationRule::Uniform, &small).unwrap();
    let other = NodeParams::new(
        2,
        SchemeKind::Full,
        vec![0.1; 3],
        vec![0.1; 3],
        0.1,
        small_weights,
    )
    .unwrap();
    assert!(matches!(
        sender.add_config(&other),
        Err(ReconfigureError::Invalid {
            reason: ConfigError::WrongLength { .. },
            ..
        })
    ));
    assert!(!sender.knows_version(2));
    // NodeParams::new checks lengths and values
    let w = scenario.weights.clone();
    assert!(matches!(
        NodeParams::new(
            2,
            SchemeKind::Full,
            vec![0.1; 6],
            vec![0.1; 7],
            0.1,
            w.clone()
        ),
        Err(ConfigError::WrongLength {
            expected: 7,
            got: 6,
            ..
        })
    ));
    assert!(matches!(
        NodeParams::new(
            2,
            SchemeKind::Full,
            vec![0.1; 7],
            vec![f64::NAN; 7],
            0.1,
            w.clone()
        ),
        Err(ConfigError::OutOfRange { .. })
    ));
    assert!(
        NodeParams::new(
            2,
            SchemeKind::ReducedDim { r: 0 },
            vec![0.1; 7],
            vec![0.1; 7],
            0.1,
            w
        )
        .is_err()
    );
}

/// The node keeps the newest `CONFIG_HISTORY` versions; its current one stays usable.
#[test]
fn config_history_is_bounded() {
    use diffusion_estimator::node::CONFIG_HISTORY;
    let scenario = Scenario::paper_fig3();
    let mut node = NodeCore::new(&scenario, FULL, 0, 1);
    node.add_config(&NodeParams::from_scenario(&scenario, SIGN, 1))
        .unwrap();
    node.switch_to(1).unwrap();
    for v in 2..2 + CONFIG_HISTORY as u64 {
        node.add_config(&NodeParams::from_scenario(&scenario, FULL, v))
            .unwrap();
    }
    assert!(node.knows_version(1), "the current version is kept");
    assert!(!node.knows_version(0));
    assert!(matches!(
        node.add_config(&NodeParams::from_scenario(&scenario, FULL, 0)),
        Err(ReconfigureError::Older { .. })
    ));
    node.switch_to(2 + CONFIG_HISTORY as u64 - 1).unwrap();
}

/// A restarted neighbour that comes back in another version (built at version 0, switched to
/// the current one before its first iteration) is followed exactly after `rejoin`.
#[test]
fn a_neighbour_restarted_in_a_new_version_is_followed() {
    let scenario = Scenario::paper_fig3();
    let (a, b) = (0, 1);
    let v2 = NodeParams::from_scenario(&scenario, PROJECTION, 2);
    let mut receiver = NodeCore::new(&scenario, SIGN, a, 5);
    receiver.add_config(&v2).unwrap();
    let mut sender = NodeCore::new(&scenario, SIGN, b, 5);
    for _ in 0..20 {
        let (seq, payload) = sender.adapt_and_encode();
        receiver.receive(b, seq, &payload).unwrap();
    }
    let mut restarted = NodeCore::new(&scenario, SIGN, b, 5);
    restarted.add_config(&v2).unwrap();
    restarted.switch_to(2).unwrap();
    receiver.rejoin(b);
    for _ in 0..20 {
        let (seq, payload) = restarted.adapt_and_encode();
        receiver.receive_at(b, seq, 2, &payload).unwrap();
        assert_eq!(receiver.replica(b).unwrap(), &restarted.snapshot().1[..]);
    }
    assert_eq!(receiver.replica_version(b), Some(2));
}

fn kind_strategy() -> impl Strategy<Value = SchemeKind> {
    prop_oneof![
        Just(SchemeKind::NoCooperation),
        Just(SchemeKind::Full),
        (1usize..=6).prop_map(|r| SchemeKind::ReducedDim { r }),
        Just(SchemeKind::SingleBitSign),
        Just(SchemeKind::SingleBitProjection),
    ]
}

/// One random version: scheme, per-node mu and sigma, std, combination rule.
fn version_strategy() -> impl Strategy<Value = (SchemeKind, Vec<f64>, Vec<f64>, f64, usize)> {
    (
        kind_strategy(),
        prop::collection::vec(0.01f64..0.4, 7),
        prop::collection::vec(0.01f64..1.0, 7),
        0.05f64..1.0,
        0usize..4,
    )
}

fn rule(i: usize) -> CombinationRule {
    match i {
        0 => CombinationRule::ScaledMetropolis { alpha: 0.1 },
        1 => CombinationRule::Metropolis,
        2 => CombinationRule::Uniform,
        _ => CombinationRule::RelativeDegree,
    }
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 256,
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    /// Random switch schedules over random schemes (several versions may share a boundary,
    /// nodes staggered at random, configs known up front or learned late, updates lost at
    /// random): every replica in sync is bit-identical to its sender's, and at the end all are.
    #[test]
    fn random_schedules_keep_replicas_identical(
        initial in 0usize..5,
        versions in prop::collection::vec((0u64..40, version_strategy()), 1..5),
        offsets in prop::collection::vec(0u64..6, 7),
        learn_late: bool,
        loss in 0u64..4,
        seed in 0u64..1000,
    ) {
        let scenario = Scenario::paper_fig3();
        let mut bases: Vec<u64> = versions.iter().map(|v| v.0).collect();
        bases.sort_unstable();
        let mut schedule = Vec::new();
        for (v, ((_, (kind, mu, sigma, std, r)), base)) in versions.iter().zip(&bases).enumerate() {
            let weights = CombinationWeights::new(&rule(*r), &scenario.topology).unwrap();
            let params =
                NodeParams::new(v as u64 + 1, *kind, mu.clone(), sigma.clone(), *std, weights).unwrap();
            for (node, offset) in offsets.iter().enumerate() {
                schedule.push(Switch { boundary: base + offset, node, params: params.clone() });
            }
        }
        let mut net = Harness::new(&scenario, initial, seed, schedule, learn_late);
        net.run(60, |t, from, to| {
            loss > 0 && (t * 31 + from as u64 * 7 + to as u64 * 3 + seed).is_multiple_of(12 / loss)
        });
        net.keyframes();
        prop_assert!(net.all_in_sync(), "{:?}", net.checked);
        for to in 0..7 {
            for &from in scenario.topology.neighbours(to) {
                let (seq, version, replica) = net.nodes[from].snapshot_versioned();
                prop_assert_eq!(net.nodes[to].applied(from), Some(seq));
                prop_assert_eq!(net.nodes[to].replica_version(from), Some(version));
                prop_assert_eq!(net.nodes[to].replica(from).unwrap(), &replica[..]);
            }
        }
        for node in &net.nodes {
            prop_assert_eq!(node.config_version(), versions.len() as u64);
        }
    }
}
