//! The protocol's rules as plain functions: node 2 of the paper's network, its neighbours'
//! updates made by their own cores (same seed, so the projections agree), time given by hand.

use std::sync::Arc;
use std::time::Duration;

use diffusion_estimator::Scenario;
use diffusion_estimator::node::NodeCore;
use diffusion_estimator::resilience::Resilience;
use diffusion_estimator::scheme::SchemeKind;
use diffusion_proto::{LinkWeights, WireConfig, WireUpdate};

use super::inbound::PENDING;
use super::presence::AHEAD;
use super::round::EARLY;
use super::{Notice, Protocol, Signals};

const SEED: u64 = 7;
/// paper-fig3's schemes: no-cooperation, full, reduced-dim (r = 1), single-bit-sign, ...
const FULL: usize = 1;
const REDUCED: usize = 2;
/// Node 2, 0-based.
const ME: usize = 1;

fn scenario() -> Arc<Scenario> {
    Arc::new(Scenario::paper_fig3())
}

fn protocol(scheme: usize, keyframe_every: u64) -> Protocol {
    let s = scenario();
    let core = NodeCore::new(&s, scheme, ME, SEED);
    let neighbours = s.topology.neighbours(ME).to_vec();
    Protocol::new(core, &neighbours, s, keyframe_every)
}

/// A neighbour `k` that runs on its own: its updates 1, 2, ... and its snapshot after each.
struct Sender {
    core: NodeCore,
}

impl Sender {
    fn new(scheme: usize, k: usize) -> Self {
        Self {
            core: NodeCore::new(&scenario(), scheme, k, SEED),
        }
    }

    /// Its next update, and its snapshot as of that update.
    fn next(&mut self) -> (WireUpdate, Vec<f64>) {
        let (seq, payload) = self.core.adapt_and_encode();
        let (_, snapshot) = self.core.snapshot();
        self.core.combine();
        let update = WireUpdate {
            sender: (self.core.index() + 1) as u32,
            seq,
            config_version: self.core.config_version(),
            payload,
            keyframe: None,
        };
        (update, snapshot)
    }
}

/// Everyone present since the start, nothing cut.
fn present(_: usize) -> Signals {
    Signals {
        alive: true,
        arrivals: 1,
        ..Signals::default()
    }
}

fn config(version: u64, kind: SchemeKind, mu: f64) -> Vec<u8> {
    let s = scenario();
    let n = s.nodes();
    WireConfig {
        version,
        nodes: n,
        kind,
        mu: vec![mu; n],
        sigma: vec![0.5; n],
        projection_std: 1.0,
        weights: LinkWeights::of(s.weights.matrix(), &s.topology),
        telemetry_hz: Some(5.0),
        resilience: Resilience::default(),
        revoked: Vec::new(),
    }
    .encode_to_vec()
}

#[test]
fn an_update_must_name_its_key_and_fit_the_dimension() {
    let mut p = protocol(REDUCED, 0);
    let k = p.neighbour(0);
    let (good, _) = Sender::new(REDUCED, k).next();

    assert!(p.check_update(0, &[0xff, 0xff, 0xff]).is_none());
    let forged = WireUpdate {
        sender: good.sender + 1,
        ..good.clone()
    };
    assert!(p.check_update(0, &forged.encode_to_vec()).is_none());
    let m = p.core.dimension();
    let oversize = WireUpdate {
        keyframe: Some(vec![0.0; 3 * m + 1]),
        ..good.clone()
    };
    assert!(p.check_update(0, &oversize.encode_to_vec()).is_none());
    assert_eq!((p.counts.malformed, p.counts.forged), (1, 2));
    let notices = p.take_notices();
    assert!(matches!(notices[0], Notice::Malformed { slot: 0, .. }));
    assert_eq!(
        notices[1],
        Notice::ForgedSender {
            slot: 0,
            from: k,
            named: good.sender + 1
        }
    );
    assert_eq!(
        notices[2],
        Notice::Oversize {
            slot: 0,
            from: k,
            m
        }
    );
    assert_eq!(
        notices[1].to_string(),
        format!(
            "update naming sender {} on node {}'s key refused",
            good.sender + 1,
            k + 1
        )
    );

    assert_eq!(p.check_update(0, &good.encode_to_vec()), Some(good));
    // no such slot: nothing, not a panic
    assert!(p.check_update(99, &[]).is_none());
}

#[test]
fn a_gap_holds_updates_until_the_resync_releases_them_in_order() {
    let mut p = protocol(REDUCED, 0);
    let k = p.neighbour(0);
    let mut sender = Sender::new(REDUCED, k);
    let sent: Vec<(WireUpdate, Vec<f64>)> = (0..5).map(|_| sender.next()).collect();

    p.deliver(0, sent[0].0.clone());
    assert_eq!(p.core.applied(k), Some(1));
    // update 2 is lost: 3, 4 and 5 are held, the replica waits for a resync
    for (u, _) in &sent[2..] {
        p.deliver(0, u.clone());
    }
    assert!(p.core.is_behind(k));
    assert_eq!(p.held(0), 3);
    assert_eq!(p.resync_seq(0), Some(5));
    assert_eq!(p.behind().collect::<Vec<_>>(), vec![0]);

    // the snapshot as of update 2 repairs the replica, then 3, 4, 5 are applied in order
    p.resynced(k, 2, 0, &sent[1].1);
    assert!(!p.core.is_behind(k));
    assert_eq!(p.core.applied(k), Some(5));
    assert_eq!(p.held(0), 0);
    assert_eq!(p.core.replica_state(k).unwrap(), sent[4].1);
    assert_eq!(p.behind().count(), 0);
}

#[test]
fn held_updates_are_bounded_the_oldest_going_first() {
    let mut p = protocol(REDUCED, 0);
    let k = p.neighbour(0);
    let mut sender = Sender::new(REDUCED, k);
    sender.next(); // update 1 never arrives
    let extra = 10;
    for _ in 0..PENDING + extra {
        p.deliver(0, sender.next().0);
    }
    assert_eq!(p.held(0), PENDING);
    let newest = (PENDING + extra + 1) as u64;
    assert_eq!(p.resync_seq(0), Some(newest));
}

#[test]
fn keyframes_go_every_k_updates_of_a_stateful_scheme_only() {
    for (scheme, stateful) in [(REDUCED, true), (FULL, false)] {
        let mut p = protocol(scheme, 3);
        assert_eq!(p.core.stateful(), stateful);
        let mut keyframes = Vec::new();
        let mut bytes = 0;
        for _ in 0..7 {
            let (seq, payload) = p.core.adapt_and_encode();
            let out = p.outgoing(seq, payload);
            assert_eq!(out.seq, seq);
            assert_eq!(out.replica, p.core.snapshot().1);
            let published = out.publish.expect("these schemes publish every update");
            bytes += published.len() as u64;
            let update = WireUpdate::decode(&published).unwrap();
            assert_eq!(update.sender, ME as u32 + 1);
            if let Some(kf) = update.keyframe {
                assert_eq!(kf, out.replica);
                keyframes.push(seq);
            }
            p.core.combine();
        }
        let expected: Vec<u64> = if stateful { vec![3, 6] } else { vec![] };
        assert_eq!(keyframes, expected, "scheme {scheme}");
        assert_eq!(p.counts.encoded_bytes_sent, bytes);
    }
}

#[test]
fn a_configuration_is_checked_added_then_switched_to_at_the_boundary() {
    let mut p = protocol(FULL, 0);
    // garbage, and an unstable step size: refused, counted, nothing changes
    p.on_config(&[1, 2, 3]);
    p.on_config(&config(1, SchemeKind::Full, 50.0));
    assert_eq!(p.counts.bad_configs, 2);
    assert_eq!(p.wanted_version(), 0);
    let notices = p.take_notices();
    assert!(matches!(
        notices[..],
        [
            Notice::ConfigRefused { version: None, .. },
            Notice::ConfigRefused {
                version: Some(1),
                ..
            }
        ]
    ));
    assert!(p.switch_if_due().is_none());

    let bytes = config(1, SchemeKind::ReducedDim { r: 2 }, 0.05);
    p.on_config(&bytes);
    assert_eq!(p.wanted_version(), 1);
    assert_eq!(p.core.config_version(), 0, "switched only at the boundary");
    let (seq, payload) = p.core.adapt_and_encode();
    p.outgoing(seq, payload);
    p.core.combine();
    let switch = p.switch_if_due().expect("version 1 is due");
    assert_eq!((switch.version, switch.seq), (1, 2));
    assert_eq!(switch.running, Some((bytes.clone(), Some(5.0))));
    assert_eq!(p.core.config_version(), 1);
    assert_eq!(p.core.kind(), SchemeKind::ReducedDim { r: 2 });
    assert!(p.switch_if_due().is_none());

    // the same version again: a no-op, said nowhere
    p.take_notices();
    p.on_config(&bytes);
    assert!(p.take_notices().is_empty());
    assert_eq!(p.counts.bad_configs, 2);
}

/// `config` with a revoked set.
fn config_revoking(version: u64, revoked: &[&str]) -> Vec<u8> {
    let mut c = WireConfig::decode(&config(version, SchemeKind::Full, 0.05)).unwrap();
    c.revoked = revoked.iter().map(|r| r.to_string()).collect();
    c.encode_to_vec()
}

#[test]
fn a_revoked_neighbour_is_dropped_at_the_switch_and_taken_back_when_unrevoked() {
    let mut p = protocol(FULL, 0);
    // node 2's neighbours are 1, 3 and 4: revoke node 3 (index 2)
    let slot = p.slot(2).unwrap();
    let mut sender = Sender::new(FULL, 2);
    p.refresh_presence(Duration::ZERO, None, present);
    let (u1, _) = sender.next();
    let u1 = p.check_update(slot, &u1.encode_to_vec()).unwrap();
    p.deliver(slot, u1);
    assert!(p.core.is_live(2));
    p.take_notices();

    // a set that leaves node 1 alone (its neighbours are 2 and 3) is refused like any bad
    // configuration, and changes nothing
    p.on_config(&config_revoking(1, &["node-2", "node-3"]));
    assert_eq!(p.counts.bad_configs, 1);
    assert!(p.switch_if_due().is_none());

    p.on_config(&config_revoking(1, &["node-3"]));
    // received, not yet run: node 3 still counts
    assert!(p.core.is_live(2) && !p.is_revoked(2));
    p.switch_if_due().expect("version 1 is due");
    assert!(p.is_revoked(2) && !p.core.is_live(2));
    let notices = p.take_notices();
    assert!(notices.contains(&Notice::Revoked {
        k: 2,
        version: 1,
        revoked: true
    }));
    // what it sends is dropped unread, its state too, and presence does not bring it back
    let (u2, s2) = sender.next();
    assert!(p.check_update(slot, &u2.encode_to_vec()).is_none());
    assert_eq!(p.counts.revoked, 1);
    p.resynced(2, 2, 0, &s2);
    assert_eq!(p.core.applied(2), Some(1));
    p.refresh_presence(Duration::from_secs(1), None, present);
    assert!(!p.core.is_live(2));
    assert!(p.behind().all(|s| s != slot));

    // version 2 takes it back: reset like a restarted neighbour, counted once it sends
    p.on_config(&config_revoking(2, &[]));
    p.switch_if_due().expect("version 2 is due");
    assert!(!p.is_revoked(2));
    assert!(p.take_notices().contains(&Notice::Revoked {
        k: 2,
        version: 2,
        revoked: false
    }));
    let (u3, s3) = sender.next();
    let u3 = p.check_update(slot, &u3.encode_to_vec()).unwrap();
    p.deliver(slot, u3);
    p.refresh_presence(Duration::from_secs(2), None, present);
    if p.core.is_behind(2) {
        // its seq went on while it was out: a resync is due, and brings it back
        assert!(p.behind().any(|s| s == slot));
        assert!(!p.core.is_live(2));
        p.resynced(2, 3, 0, &s3);
        p.refresh_presence(Duration::from_secs(3), None, present);
    }
    assert!(p.core.is_live(2));
}

#[test]
fn updates_of_an_unknown_version_wait_for_that_configuration() {
    let mut p = protocol(FULL, 0);
    let k = p.neighbour(0);
    let bytes = config(1, SchemeKind::Full, 0.05);
    let mut sender = Sender::new(FULL, k);
    let params = WireConfig::decode(&bytes)
        .unwrap()
        .params(&scenario().topology)
        .unwrap();
    sender.core.add_config(&params).unwrap();
    sender.core.switch_to(1).unwrap();
    let (update, _) = sender.next();
    assert_eq!(update.config_version, 1);

    p.deliver(0, update);
    assert_eq!(p.held(0), 1);
    assert!(matches!(
        p.take_notices()[..],
        [Notice::UnknownVersion { version: 1, .. }]
    ));
    p.on_config(&bytes);
    assert_eq!(p.held(0), 0);
    assert_eq!(p.core.applied(k), Some(1));
}

#[test]
fn a_silent_neighbour_goes_stale_and_comes_back_when_heard() {
    let mut p = protocol(FULL, 0);
    let k = p.neighbour(0);
    let stale = Some(Duration::from_secs(2));
    p.refresh_presence(Duration::ZERO, stale, present);
    assert!(p.core.is_live(k));
    // the others are heard from; slot 0 is not
    for slot in 1..p.slots() {
        p.heard(slot, Duration::from_secs(3));
    }
    p.refresh_presence(Duration::from_secs(3), stale, present);
    assert!(!p.core.is_live(k));
    assert!((1..p.slots()).all(|s| p.core.is_live(p.neighbour(s))));
    assert_eq!(p.take_notices(), vec![Notice::Live { k, live: false }]);
    p.heard(0, Duration::from_secs(4));
    p.refresh_presence(Duration::from_secs(4), stale, present);
    assert!(p.core.is_live(k));
    // lockstep gives no staleness bound: silence alone never removes a neighbour
    p.refresh_presence(Duration::from_secs(100), None, present);
    assert!(p.core.is_live(k));
    // its token gone: out
    p.refresh_presence(Duration::from_secs(100), None, |slot| Signals {
        alive: slot != 0,
        ..present(slot)
    });
    assert!(!p.core.is_live(k));
}

#[test]
fn a_restarted_neighbour_is_reset_and_counts_again_after_its_first_update() {
    let mut p = protocol(REDUCED, 0);
    let k = p.neighbour(0);
    let mut before = Sender::new(REDUCED, k);
    p.refresh_presence(Duration::ZERO, None, present);
    for _ in 0..3 {
        p.deliver(0, before.next().0);
    }
    let (_, _) = before.next();
    p.deliver(0, before.next().0); // a gap: held
    assert_eq!(p.held(0), 1);

    let restarted = |slot: usize| Signals {
        arrivals: if slot == 0 { 2 } else { 1 },
        ..present(slot)
    };
    p.take_notices();
    p.refresh_presence(Duration::from_secs(1), None, restarted);
    assert_eq!(
        p.take_notices(),
        vec![Notice::Restarted { k }, Notice::Live { k, live: false }]
    );
    assert!(p.is_joining(0));
    assert_eq!(p.held(0), 0, "what was held of its past life is dropped");
    assert!(
        !p.waits_for(0, 5, true),
        "a lockstep round does not wait for it"
    );

    // its new life from update 1
    let mut after = Sender::new(REDUCED, k);
    p.deliver(0, after.next().0);
    p.refresh_presence(Duration::from_secs(2), None, restarted);
    assert!(!p.is_joining(0));
    assert!(p.core.is_live(k));
    assert_eq!(p.core.applied(k), Some(1));
}

#[test]
fn an_unpaced_node_waits_for_a_neighbour_more_than_ahead_behind() {
    let mut p = protocol(FULL, 0);
    p.refresh_presence(Duration::ZERO, None, present);
    // every neighbour's updates 1..=3 arrived but slot 0's 2 and 3 (it is slow)
    for slot in 0..p.slots() {
        let mut sender = Sender::new(FULL, p.neighbour(slot));
        for i in 0..3 {
            let (u, _) = sender.next();
            if slot != 0 || i == 0 {
                p.deliver(slot, u);
            }
        }
    }
    // a neighbour at update a holds back iteration t when a + AHEAD + 1 < t
    assert!(!p.holds_back(1 + AHEAD + 1, present));
    assert!(p.holds_back(1 + AHEAD + 2, present));
    // not when the link is cut, nor when it is gone
    let cut = |slot: usize| Signals {
        cut: slot == 0,
        ..present(slot)
    };
    assert!(!p.holds_back(1 + AHEAD + 2, cut));
    let gone = |slot: usize| Signals {
        alive: slot != 0,
        ..present(slot)
    };
    assert!(!p.holds_back(1 + AHEAD + 2, gone));
    // the others hold it back later
    assert!(p.holds_back(3 + AHEAD + 2, cut));
}

#[test]
fn a_round_waits_for_its_updates_and_holds_the_early_ones() {
    let mut p = protocol(FULL, 0);
    p.refresh_presence(Duration::ZERO, None, present);
    let slots = p.slots();
    let mut senders: Vec<Sender> = (0..slots)
        .map(|s| Sender::new(FULL, p.neighbour(s)))
        .collect();
    let first: Vec<WireUpdate> = senders.iter_mut().map(|s| s.next().0).collect();
    let second: Vec<WireUpdate> = senders.iter_mut().map(|s| s.next().0).collect();

    let mut round = p.begin_round(1, |_| true);
    assert_eq!(round.missing(), (0..slots).collect::<Vec<_>>());
    // slot 0's update 2 comes first: held for round 2, slot 0 still missing
    p.take(&mut round, 0, second[0].clone());
    assert_eq!(round.missing().len(), slots);
    for (slot, u) in first.iter().enumerate().skip(1) {
        p.take(&mut round, slot, u.clone());
    }
    assert_eq!(round.missing(), [0]);
    assert_eq!(p.to_resync(round), vec![(0, Some(1))]);

    // round 2 takes the held update of slot 0 at once (its replica is repaired by round 1's
    // resync in the shell; here by its update 1, late)
    p.deliver(0, first[0].clone());
    let round = p.begin_round(2, |_| true);
    assert_eq!(round.missing(), (1..slots).collect::<Vec<_>>());
    assert_eq!(p.core.applied(p.neighbour(0)), Some(2));
    // a slot without its token is not waited for
    let round = p.begin_round(3, |slot| slot != 1);
    assert!(!round.missing().contains(&1));
}

#[test]
fn early_updates_are_bounded() {
    let mut p = protocol(FULL, 0);
    p.refresh_presence(Duration::ZERO, None, present);
    let mut sender = Sender::new(FULL, p.neighbour(0));
    let mut round = p.begin_round(1, |_| true);
    sender.next();
    for _ in 0..EARLY + 5 {
        p.take(&mut round, 0, sender.next().0);
    }
    // the first EARLY held; the rest dropped (their rounds resync)
    assert_eq!(p.peers[0].early.len(), EARLY);
    assert_eq!(
        p.peers[0].early.last_key_value().map(|(s, _)| *s),
        Some(EARLY as u64 + 1)
    );
}
