//! The harness runs lockstep networks too: the 7-node paper network equals the simulator's
//! trial bit for bit, lossless and with 10% of the updates lost (each loss is resynced within
//! its round), and every replica agrees with its sender between rounds.

use std::sync::Arc;
use std::time::Duration;

use diffusion_estimator::Scenario;
use diffusion_estimator::sim::Trial;
use diffusion_harness::{Faults, Harness, HarnessConfig, scheme_index};
use diffusion_node::Mode;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lockstep_through_the_harness_equals_the_simulator() {
    let _serial = diffusion_harness::one_at_a_time().await;
    let scenario = Arc::new(Scenario::paper_fig3());
    // long enough that the replica checks below (7 nodes, each a few state queries) are done
    // well before the last round: a node past it lingers briefly, then stops answering
    let (seed, iterations) = (9, 1000);
    let mut trial = Trial::new(&scenario, seed);
    trial.run(iterations);
    for (label, loss) in [("reduced-dim-r1", 0.0), ("single-bit-projection", 0.1)] {
        let scheme = scheme_index(&scenario, label).expect("a scheme of paper-fig3");
        let mut config =
            HarnessConfig::new(format!("lockstep-{label}"), scenario.clone(), scheme, seed);
        config.mode = Mode::Lockstep;
        config.iterations = Some(iterations);
        let faults = Arc::new(Faults::default());
        faults.set_drop_all(loss);
        config.faults = faults;
        let harness = Harness::start(config).await.expect("harness starts");
        let all: Vec<usize> = (0..harness.nodes()).collect();
        harness
            .wait_until(
                |h| all.iter().all(|&k| h.iteration(k) >= 20),
                Duration::from_secs(20),
            )
            .await
            .expect("rounds go on");
        for &k in &all {
            let check = harness
                .check_replicas(k, Duration::from_secs(5))
                .await
                .expect("node answers");
            assert!(check.mismatches.is_empty(), "{label}: {check:?}");
        }
        harness
            .wait_finished(Duration::from_secs(60))
            .await
            .expect("every node does its rounds");
        let reports = harness.stop().await.expect("clean stop");
        for r in &reports {
            assert_eq!(r.iterations, iterations);
            assert_eq!(
                &r.estimate[..],
                trial.network(scheme).estimate(r.index),
                "{label} with {loss} loss: node {}",
                r.index + 1
            );
        }
        if loss > 0.0 {
            assert!(reports.iter().map(|r| r.counters.resyncs).sum::<u64>() > 0);
        }
    }
}

/// The `state` snapshots a query of `selector` gets back within `timeout`, decoded.
async fn snapshots(
    session: &zenoh::Session,
    selector: String,
    timeout: Duration,
) -> Vec<diffusion_proto::Snapshot> {
    let replies = session
        .get(selector)
        .consolidation(zenoh::query::ConsolidationMode::None)
        .timeout(timeout)
        .await
        .expect("query sent");
    let mut out = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.into_result() {
            out.push(
                diffusion_proto::Snapshot::decode(&sample.payload().to_bytes())
                    .expect("a snapshot"),
            );
        }
    }
    out
}

/// A lockstep neighbour asks for the round it is in, which the node may not have done yet:
/// the node holds the query and answers when it has done that round, so the asker does not
/// poll. Node 1 is frozen at a round boundary: a question about its next round gets no answer
/// while it is frozen and exactly that round's snapshot once it goes on; a question far ahead
/// (no neighbour's honest one) is not held and gets nothing.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_state_query_ahead_is_answered_when_the_round_is_done() {
    let _serial = diffusion_harness::one_at_a_time().await;
    let scenario = Arc::new(Scenario::paper_fig3());
    let scheme = scheme_index(&scenario, "reduced-dim-r1").expect("a scheme of paper-fig3");
    let mut config = HarnessConfig::new("lockstep-parked", scenario.clone(), scheme, 4);
    config.mode = Mode::Lockstep;
    config.iterations = Some(100_000);
    let harness = Harness::start(config).await.expect("harness starts");
    harness
        .wait_until(|h| h.iteration(0) >= 20, Duration::from_secs(20))
        .await
        .expect("rounds go on");
    harness.faults().freeze(0);
    tokio::time::sleep(Duration::from_millis(300)).await;
    let observer = harness.observer().expect("running").clone();
    let state = harness.keys().state(1);
    let latest = snapshots(&observer, state.clone(), Duration::from_secs(2)).await;
    let last = latest.first().expect("node 1 answers with its latest").seq;
    let ask = last + 1;
    let held = {
        let (observer, selector) = (observer.clone(), format!("{state}?seq={ask}"));
        tokio::spawn(async move { snapshots(&observer, selector, Duration::from_secs(10)).await })
    };
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert!(
        !held.is_finished(),
        "answered round {ask} while frozen after round {last}"
    );
    harness.faults().thaw(0);
    let answers = held.await.expect("the query task");
    assert_eq!(answers.len(), 1, "{answers:?}");
    assert_eq!((answers[0].sender, answers[0].seq), (1, ask));
    let far = snapshots(
        &observer,
        format!("{state}?seq={}", last + 100_000),
        Duration::from_secs(1),
    )
    .await;
    assert!(far.is_empty(), "{far:?}");
    harness.stop().await.expect("clean stop");
}
