//! The tests of the whole node: a lockstep network of [`NodeCore`]s against the simulator, bit
//! for bit, every scheme, under attack and with the resilient combination; and the lockstep
//! harness ([`lockstep`]) the other test modules of the node use.

use super::*;
use crate::resilience::Resilience;
use crate::scheme::Payload;
use crate::sim::Trial;

/// Runs the nodes of `scheme` in lockstep for `iterations`, delivering `deliver(t, from, to)`.
#[allow(clippy::needless_range_loop)] // nodes address each other by index
pub(super) fn lockstep(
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
        let sent: Vec<(u64, Payload)> = nodes.iter_mut().map(NodeCore::adapt_and_encode).collect();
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

/// A restarted node starts from its neighbours' estimate: its own estimate and what its
/// neighbours will hold of it (its snapshot) start there, only before its first iteration,
/// and only from `m` finite values.
#[test]
fn a_warm_start_starts_the_estimate_and_the_replica_there() {
    let s = Scenario::paper_fig3();
    let m = s.dimension();
    // single-bit-sign: a stateful replica
    let mut node = NodeCore::new(&s, 3, 0, 7);
    assert!(node.stateful());
    assert!(!node.warm_start(&vec![0.5; m + 1]));
    assert!(!node.warm_start(&[f64::NAN; 6][..m.min(6)]));
    assert!(!node.warm_start(&vec![1e9; m]));
    let start: Vec<f64> = (0..m).map(|j| 0.1 * j as f64 - 0.2).collect();
    assert!(node.warm_start(&start));
    assert_eq!(node.estimate(), &start[..]);
    assert_eq!(&node.snapshot().1[..m], &start[..]);
    node.adapt_and_encode();
    node.combine();
    // one step from there, not from zero: the replica moved by one sign step (sigma 0.01)
    let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let moved: Vec<f64> = node.snapshot().1[..m]
        .iter()
        .zip(&start)
        .map(|(a, b)| a - b)
        .collect();
    assert!(norm(&moved) < 0.1 * norm(&start), "{moved:?}");
    assert!(!node.warm_start(&start), "only before the first iteration");
}
