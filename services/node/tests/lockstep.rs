//! Seven nodes, each with its own zenoh session on loopback (a clique of TCP links, multicast
//! off), run the paper network in lockstep: the result equals the simulator's trial exactly.

use std::sync::Arc;
use std::time::Duration;

use diffusion_estimator::Scenario;
use diffusion_estimator::scheme::SchemeKind;
use diffusion_estimator::sim::Trial;
use diffusion_harness::Faults;
use diffusion_node::{Mode, NodeReport, NodeSpec, run_node};
use tokio_util::sync::CancellationToken;

mod common;
use common::sessions;

async fn run_network(
    sessions: &[zenoh::Session],
    scenario: &Arc<Scenario>,
    scheme: usize,
    seed: u64,
    iterations: u64,
    drop_fraction: f64,
) -> Vec<NodeReport> {
    // One network at a time in this binary: a round waits 20 ms for its updates before it
    // resyncs, and three 7-node networks at once on two cores can stall a node that long
    // (a lossless run then counts resyncs that no loss caused).
    let _serial = diffusion_harness::one_at_a_time().await;
    let shutdown = CancellationToken::new();
    let faults = Arc::new(Faults::default());
    faults.set_drop_all(drop_fraction);
    let mut tasks = Vec::new();
    for (index, session) in sessions.iter().enumerate() {
        let mut spec = NodeSpec::new(
            format!("lockstep-test-{scheme}-{drop_fraction}-{iterations}"),
            scenario.clone(),
            scheme,
            index,
            seed,
        );
        spec.iterations = Some(iterations);
        spec.mode = Mode::Lockstep;
        spec.startup_timeout = Duration::from_secs(20);
        // keyframes would repair some losses without a resync: off, so every loss resyncs
        spec.keyframe_every = 0;
        spec.hooks = Some(faults.clone());
        let session = session.clone();
        let shutdown = shutdown.clone();
        tasks.push(tokio::spawn(async move {
            run_node(&session, spec, shutdown).await
        }));
    }
    let mut reports = Vec::new();
    for task in tasks {
        reports.push(task.await.unwrap().unwrap());
    }
    reports
}

/// The simulator's trial with `seed` after `iterations`: the reference the nodes must match.
fn simulated(scenario: &Scenario, seed: u64, iterations: u64) -> Trial<'_> {
    let mut trial = Trial::new(scenario, seed);
    trial.run(iterations);
    trial
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lockstep_over_zenoh_equals_the_simulator() {
    let scenario = Arc::new(Scenario::paper_fig3());
    let (seed, iterations) = (4, 60);
    let sessions = sessions(scenario.nodes()).await;
    let trial = simulated(&scenario, seed, iterations);
    for (scheme, spec) in scenario.schemes.iter().enumerate() {
        let reports = run_network(&sessions, &scenario, scheme, seed, iterations, 0.0).await;
        for r in &reports {
            assert_eq!(r.iterations, iterations);
            assert_eq!(
                &r.estimate[..],
                trial.network(scheme).estimate(r.index),
                "{} node {}",
                spec.label,
                r.index + 1
            );
        }
    }
    for s in sessions {
        let _ = tokio::time::timeout(Duration::from_secs(5), s.close()).await;
    }
}

/// With 1%, 10% and 30% of the updates lost on every link, every lost update is replaced by a
/// resync from the sender's state within its round: the run still equals the simulator
/// exactly, and the resyncs are counted.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lost_updates_are_resynced_exactly() {
    let scenario = Arc::new(Scenario::paper_fig3());
    let (seed, iterations) = (6, 60);
    let sessions = sessions(scenario.nodes()).await;
    let trial = simulated(&scenario, seed, iterations);
    let sign = 3;
    for drop_fraction in [0.01, 0.1, 0.3] {
        let reports =
            run_network(&sessions, &scenario, sign, seed, iterations, drop_fraction).await;
        let resyncs: u64 = reports.iter().map(|r| r.counters.resyncs).sum();
        if drop_fraction >= 0.1 {
            assert!(resyncs > 0, "no resync at {drop_fraction}");
        }
        for r in &reports {
            assert!(r.msd.is_some_and(f64::is_finite));
            assert_eq!(
                &r.estimate[..],
                trial.network(sign).estimate(r.index),
                "loss {drop_fraction}"
            );
        }
    }
    for s in sessions {
        let _ = tokio::time::timeout(Duration::from_secs(5), s.close()).await;
    }
}

/// `batched-single-bit` publishes an update only at its batch ends: each node sends
/// `iterations / B` messages, a round waits only for the neighbours whose batch is due, and the
/// run still equals the simulator exactly, without a resync. With batches lost, every loss is
/// a gap that the round's resync repairs exactly, also with B = 100 (more rounds between two
/// batches than a node keeps states: the held iterations share one).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn batched_updates_are_published_once_per_batch() {
    let frontier = Scenario::frontier();
    let batched = frontier
        .schemes
        .iter()
        .position(|s| s.label == "batched-single-bit-x4")
        .expect("frontier has batched-single-bit-x4");
    let sessions = sessions(frontier.nodes()).await;
    let links: u64 = (0..frontier.nodes())
        .map(|k| frontier.topology.neighbours(k).len() as u64)
        .sum();
    for (batch, iterations, losses) in [(4u64, 60, [0.0, 0.1]), (100, 300, [0.0, 0.3])] {
        let mut scenario = frontier.clone();
        scenario.schemes[batched].kind = SchemeKind::BatchedSingleBit {
            batch: batch as usize,
        };
        let scenario = Arc::new(scenario);
        let seed = 8;
        let trial = simulated(&scenario, seed, iterations);
        for drop_fraction in losses {
            let reports = run_network(
                &sessions,
                &scenario,
                batched,
                seed,
                iterations,
                drop_fraction,
            )
            .await;
            let resyncs: u64 = reports.iter().map(|r| r.counters.resyncs).sum();
            let what = format!("B = {batch}, loss {drop_fraction}");
            for r in &reports {
                assert_eq!(r.counters.updates_sent, iterations / batch, "{what}");
                assert_eq!(r.counters.payload_bits_sent, iterations, "{what}");
                assert_eq!(
                    &r.estimate[..],
                    trial.network(batched).estimate(r.index),
                    "{what}: node {}",
                    r.index + 1
                );
            }
            if drop_fraction == 0.0 {
                assert_eq!(resyncs, 0, "{what}");
                let received: u64 = reports.iter().map(|r| r.counters.updates_received).sum();
                // one update per batch per directed link
                assert_eq!(received, links * (iterations / batch), "{what}");
            } else {
                assert!(resyncs > 0, "{what}: no resync");
            }
        }
    }
    for s in sessions {
        let _ = tokio::time::timeout(Duration::from_secs(5), s.close()).await;
    }
}
