//! Well-formed lies fed to a node's core, as structured property tests: generated updates
//! (any seq, any configuration version, payloads of every scheme with values up to `1e300`),
//! keyframes and snapshots, between honest lockstep rounds of the paper network.
//!
//! Whatever arrives: nothing panics (these tests run with overflow checks on, like the whole
//! release profile of this workspace), no replica holds a value that is not finite, no
//! counter or seq goes past [`MAX_SEQ`], and once the lies stop the replica of the attacked
//! neighbour equals that neighbour's own state again within [`RECOVER_AFTER`] + 2 keyframe
//! periods of honest rounds: one bad message never freezes or corrupts a replica for good.

use diffusion_estimator::Scenario;
use diffusion_estimator::limits::{MAX_SEQ, RECOVER_AFTER};
use diffusion_estimator::node::{NodeCore, ReceiveError};
use diffusion_estimator::scheme::{Payload, SchemeKind};
use proptest::prelude::*;

/// Honest keyframes every this many rounds (as the node service's `keyframe_every`).
const KEYFRAME_EVERY: u64 = 10;

/// The paper network under scheme `scheme`, in lockstep.
struct Net {
    cores: Vec<NodeCore>,
    neighbours: Vec<Vec<usize>>,
}

impl Net {
    fn new(scenario: &Scenario, scheme: usize) -> Self {
        let cores = (0..scenario.nodes())
            .map(|i| NodeCore::new(scenario, scheme, i, 5))
            .collect();
        let neighbours = (0..scenario.nodes())
            .map(|i| scenario.topology.neighbours(i).to_vec())
            .collect();
        Self { cores, neighbours }
    }

    /// One honest round: every node adapts and sends (a keyframe every
    /// [`KEYFRAME_EVERY`]), every receiver delivers, a replica still behind takes its
    /// sender's snapshot of the round (the lockstep resync), then all combine.
    fn round(&mut self) {
        let sent: Vec<(u64, Payload)> = self
            .cores
            .iter_mut()
            .map(NodeCore::adapt_and_encode)
            .collect();
        let snapshots: Vec<(u64, u64, Vec<f64>)> = self
            .cores
            .iter()
            .map(NodeCore::snapshot_versioned)
            .collect();
        for (k, (seq, payload)) in sent.iter().enumerate() {
            let keyframe = seq
                .is_multiple_of(KEYFRAME_EVERY)
                .then(|| snapshots[k].2.clone());
            for &i in &self.neighbours[k] {
                let _ = self.cores[i].deliver(k, *seq, 0, payload, keyframe.as_deref());
            }
        }
        for i in 0..self.cores.len() {
            for &k in &self.neighbours[i] {
                if self.cores[i].is_behind(k) {
                    let (seq, version, state) = &snapshots[k];
                    let _ = self.cores[i].apply_snapshot_at(k, *seq, *version, state);
                }
            }
        }
        for core in &mut self.cores {
            core.combine();
        }
    }
}

/// A lie: what node `VICTIM` receives as from node `LIAR`.
#[derive(Debug, Clone)]
enum Lie {
    Update {
        seq: Seq,
        version: u64,
        payload: Payload,
        keyframe: Option<Vec<f64>>,
    },
    Snapshot {
        seq: Seq,
        version: u64,
        state: Vec<f64>,
    },
}

/// A seq relative to the liar's honest one, or absolute.
#[derive(Debug, Clone, Copy)]
enum Seq {
    Ahead(u64),
    Behind(u64),
    Absolute(u64),
}

impl Seq {
    fn at(self, honest: u64) -> u64 {
        match self {
            Seq::Ahead(d) => honest.saturating_add(d),
            Seq::Behind(d) => honest.saturating_sub(d),
            Seq::Absolute(s) => s,
        }
    }
}

const LIAR: usize = 0;
const VICTIM: usize = 1;

fn value() -> impl Strategy<Value = f64> {
    prop_oneof![-10.0f64..10.0, -1e300f64..1e300, Just(1e4), Just(-1e5)]
}

fn values(max: usize) -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(value(), 0..=max)
}

/// A state of the replica's own shape (`m = 6` values of an estimate's size: a plausible lie)
/// or anything.
fn state() -> impl Strategy<Value = Vec<f64>> {
    prop_oneof![prop::collection::vec(-10.0f64..10.0, 6), values(20)]
}

fn seq() -> impl Strategy<Value = Seq> {
    prop_oneof![
        (0u64..40).prop_map(Seq::Ahead),
        (0u64..40).prop_map(Seq::Behind),
        (0u64..4_000_000).prop_map(Seq::Ahead),
        any::<u64>().prop_map(Seq::Absolute),
        Just(Seq::Absolute(u64::MAX)),
        Just(Seq::Absolute(MAX_SEQ)),
    ]
}

fn payload() -> impl Strategy<Value = Payload> {
    prop_oneof![
        Just(Payload::Nothing),
        values(8).prop_map(Payload::Estimate),
        values(8).prop_map(Payload::Projected),
        any::<bool>().prop_map(Payload::SignBit),
        any::<bool>().prop_map(Payload::ProjectionBit),
        any::<bool>().prop_map(Payload::AdaptiveBit),
        values(8).prop_map(Payload::Partial),
        (2u8..=16, prop::collection::vec(any::<u16>(), 0..8))
            .prop_map(|(bits, levels)| Payload::Quantized { bits, levels }),
        prop::collection::vec(any::<bool>(), 0..40).prop_map(Payload::Batch),
    ]
}

fn version() -> impl Strategy<Value = u64> {
    prop_oneof![Just(0u64), Just(1), any::<u64>()]
}

fn lie() -> impl Strategy<Value = Lie> {
    prop_oneof![
        (seq(), version(), payload(), prop::option::of(state())).prop_map(
            |(seq, version, payload, keyframe)| Lie::Update {
                seq,
                version,
                payload,
                keyframe
            }
        ),
        (seq(), version(), state()).prop_map(|(seq, version, state)| Lie::Snapshot {
            seq,
            version,
            state
        }),
    ]
}

fn check(scheme: &str, lies: &[Lie]) -> Result<(), TestCaseError> {
    let scenario = Scenario::paper_fig3();
    let scheme = scenario
        .schemes
        .iter()
        .position(|s| s.label == scheme)
        .expect("a scheme of paper-fig3");
    let mut net = Net::new(&scenario, scheme);
    for _ in 0..30 {
        net.round();
    }
    for (i, lie) in lies.iter().enumerate() {
        let honest = net.cores[LIAR].iteration();
        let victim = &mut net.cores[VICTIM];
        let result = match lie {
            Lie::Update {
                seq,
                version,
                payload,
                keyframe,
            } => victim.deliver(LIAR, seq.at(honest), *version, payload, keyframe.as_deref()),
            Lie::Snapshot {
                seq,
                version,
                state,
            } => victim
                .apply_snapshot_at(LIAR, seq.at(honest), *version, state)
                .map(|()| diffusion_estimator::node::Delivered::Resynced),
        };
        if let Err(ReceiveError::NotANeighbour(_)) = result {
            return Err(TestCaseError::fail("the liar is a neighbour"));
        }
        let replica = victim.replica_state(LIAR).expect("a neighbour");
        prop_assert!(replica.iter().all(|x| x.is_finite()), "{replica:?}");
        prop_assert!(victim.applied(LIAR).is_some_and(|a| a <= MAX_SEQ));
        if i % 3 == 2 {
            net.round();
        }
    }
    // the lies stop: honest rounds repair the replica
    let rounds = u64::from(RECOVER_AFTER) + 2 * KEYFRAME_EVERY + 2;
    for _ in 0..rounds {
        net.round();
    }
    let sender = net.cores[LIAR].snapshot_versioned();
    let victim = &net.cores[VICTIM];
    prop_assert!(!victim.is_behind(LIAR));
    prop_assert_eq!(victim.applied(LIAR), Some(sender.0));
    prop_assert_eq!(victim.replica_state(LIAR), Some(sender.2));
    prop_assert!(victim.estimate().iter().all(|x| x.is_finite()));
    let c = victim.counters();
    prop_assert!(c.updates_received <= 1 << 20 && c.resyncs <= 1 << 20);
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn lies_to_a_reduced_dim_replica_never_stick(lies in prop::collection::vec(lie(), 1..24)) {
        check("reduced-dim-r1", &lies)?;
    }

    #[test]
    fn lies_to_a_single_bit_replica_never_stick(lies in prop::collection::vec(lie(), 1..24)) {
        check("single-bit-sign", &lies)?;
    }

    #[test]
    fn lies_to_a_full_replica_never_stick(lies in prop::collection::vec(lie(), 1..24)) {
        check("full", &lies)?;
    }
}

/// The bounds themselves, one lie at a time, on `reduced-dim-r1`.
#[test]
fn each_kind_of_lie_is_refused_as_it_should() {
    let scenario = Scenario::paper_fig3();
    let scheme = scenario
        .schemes
        .iter()
        .position(|s| s.kind == SchemeKind::ReducedDim { r: 1 })
        .expect("reduced-dim-r1");
    let mut net = Net::new(&scenario, scheme);
    for _ in 0..20 {
        net.round();
    }
    let honest = net.cores[LIAR].iteration();
    let v = &mut net.cores[VICTIM];
    let before = v.replica_state(LIAR);
    // far ahead: refused, nothing moves
    for seq in [u64::MAX, MAX_SEQ + 1, honest + 2_000_000] {
        let e = v
            .deliver(
                LIAR,
                seq,
                0,
                &Payload::Projected(vec![0.1]),
                Some(&[0.5; 6]),
            )
            .unwrap_err();
        assert!(matches!(e, ReceiveError::Implausible { .. }), "{e}");
        let e = v.apply_snapshot_at(LIAR, seq, 0, &[0.5; 6]).unwrap_err();
        assert!(matches!(e, ReceiveError::Implausible { .. }), "{e}");
    }
    assert_eq!(v.replica_state(LIAR), before);
    assert_eq!(v.applied(LIAR), Some(honest));
    assert!(!v.is_behind(LIAR));
    // beyond the value bound: refused like NaN (the replica waits for a resync)
    let e = v
        .deliver(LIAR, honest + 1, 0, &Payload::Projected(vec![1e6]), None)
        .unwrap_err();
    assert!(matches!(e, ReceiveError::Rejected { .. }), "{e}");
    assert_eq!(v.replica_state(LIAR), before);
    let e = v
        .apply_snapshot_at(LIAR, honest + 1, 0, &[1e6, 0.0, 0.0, 0.0, 0.0, 0.0])
        .unwrap_err();
    assert!(matches!(e, ReceiveError::Rejected { .. }), "{e}");
    assert_eq!(v.replica_state(LIAR), before);
    let c = v.counters();
    assert_eq!(c.implausible, 6);
    // a plausible lie moves the replica ahead; the honest updates, stale now, bring it back
    v.apply_snapshot_at(LIAR, honest + 500, 0, &[9.0; 6])
        .expect("plausible");
    for _ in 0..RECOVER_AFTER + 2 {
        net.round();
    }
    let v = &net.cores[VICTIM];
    assert_eq!(v.counters().recoveries, 1);
    let sender = net.cores[LIAR].snapshot_versioned();
    assert_eq!(v.replica_state(LIAR), Some(sender.2));
}
