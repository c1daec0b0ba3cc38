//! `NodeCore` for external data and for neighbours that restart: refused observations change
//! nothing, and a rejoined neighbour's replica follows its fresh incarnation exactly.

use diffusion_estimator::Scenario;
use diffusion_estimator::error::DecodeError;
use diffusion_estimator::node::{NodeCore, ReceiveError};

fn scheme(scenario: &Scenario, label: &str) -> usize {
    scenario
        .schemes
        .iter()
        .position(|s| s.label == label)
        .unwrap()
}

#[test]
fn external_observations_are_checked() {
    let scenario = Scenario::paper_fig3();
    let mut node = NodeCore::new(&scenario, scheme(&scenario, "full"), 0, 1);
    assert_eq!(
        node.adapt_and_encode_with(&[0.0; 5], 1.0).unwrap_err(),
        DecodeError::WrongDimension {
            expected: 6,
            got: 5
        }
    );
    assert_eq!(
        node.adapt_and_encode_with(&[0.0; 6], f64::NAN).unwrap_err(),
        DecodeError::NotFinite
    );
    assert_eq!(
        node.iteration(),
        0,
        "a refused observation is not an iteration"
    );
    let (seq, _) = node
        .adapt_and_encode_with(&[1.0, 0.0, 0.0, 0.0, 0.0, 0.0], 2.0)
        .unwrap();
    assert_eq!(seq, 1);
    node.combine();
    // LMS from w = 0 with mu = 0.3: phi_1 = 0.3 * 2 = 0.6, and full combines phi only with
    // neighbours' replicas (still at their initial zeros) weighted by the self weight
    assert!(node.estimate()[0] > 0.0 && node.estimate()[1..].iter().all(|&x| x == 0.0));
    node.set_target(None);
    assert_eq!(node.msd(), None);
}

#[test]
fn a_rejoined_neighbour_is_followed_from_update_one() {
    let scenario = Scenario::paper_fig3();
    let s = scheme(&scenario, "single-bit-sign");
    let (a, b) = (0, 1); // nodes 1 and 2 are neighbours
    let mut receiver = NodeCore::new(&scenario, s, a, 3);
    let mut sender = NodeCore::new(&scenario, s, b, 3);
    for _ in 0..50 {
        let (seq, payload) = sender.adapt_and_encode();
        receiver.receive(b, seq, &payload).unwrap();
    }
    assert_eq!(receiver.applied(b), Some(50));
    // the sender restarts: a fresh core, counting from 1 again
    let mut restarted = NodeCore::new(&scenario, s, b, 3);
    let (seq, payload) = restarted.adapt_and_encode();
    assert!(matches!(
        receiver.receive(b, seq, &payload),
        Err(ReceiveError::Stale { .. })
    ));
    receiver.rejoin(b);
    assert_eq!(receiver.applied(b), Some(0));
    // its update 1 was lost in the meantime: update 2 is a gap, then a snapshot repairs it
    let (seq, payload) = restarted.adapt_and_encode();
    assert!(matches!(
        receiver.receive(b, seq, &payload),
        Err(ReceiveError::Gap { .. })
    ));
    assert!(receiver.is_behind(b));
    let (snap_seq, replica) = restarted.snapshot();
    receiver.apply_snapshot(b, snap_seq, &replica).unwrap();
    for _ in 0..20 {
        let (seq, payload) = restarted.adapt_and_encode();
        receiver.receive(b, seq, &payload).unwrap();
    }
    assert_eq!(receiver.applied(b), Some(restarted.iteration()));
    assert!(!receiver.is_behind(b));
}
