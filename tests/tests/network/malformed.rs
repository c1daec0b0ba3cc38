//! Malformed and ill-fitting updates injected on a node's update key by another zenoh
//! session (the observer here, any client in a deployment): bytes that are not protobuf, an
//! oversize message, NaN, sender 0, seq 0, a payload of the wrong scheme and one of the wrong
//! dimension. The receivers count and drop them and keep running; no NaN gets in, and every
//! replica still agrees with its sender.

use std::sync::Arc;
use std::time::Duration;

use diffusion_estimator::Scenario;
use diffusion_estimator::scheme::Payload;
use diffusion_harness::{Harness, HarnessConfig, db, scheme_index};
use diffusion_node::Mode;
use diffusion_proto::WireUpdate;
use zenoh::qos::CongestionControl;

/// 0-based: node 2, whose updates nodes 1, 3 and 4 follow.
const SENDER: usize = 1;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn malformed_updates_are_counted_and_change_nothing() {
    let _serial = diffusion_harness::one_at_a_time().await;
    let scenario = Arc::new(Scenario::paper_fig3());
    let scheme = scheme_index(&scenario, "reduced-dim-r1").expect("a scheme of paper-fig3");
    let mut config = HarnessConfig::new("malformed", scenario.clone(), scheme, 8);
    config.mode = Mode::FreeRunning {
        rate_hz: Some(1000.0),
    };
    let harness = Harness::start(config).await.expect("harness starts");
    let n = harness.nodes();
    let all: Vec<usize> = (0..n).collect();
    let receivers = scenario.topology.neighbours(SENDER).to_vec();
    let wait = Duration::from_secs(30);
    harness
        .wait_until(|h| all.iter().all(|&k| h.iteration(k) >= 400), wait)
        .await
        .expect("converges");
    let before = harness.mean_msd(&all, 200..=400).expect("telemetry");
    let rejected_before: Vec<u64> = receivers
        .iter()
        .map(|&k| harness.telemetry(k).map_or(0, |t| t.updates_rejected))
        .collect();

    let seq = harness.iteration(SENDER);
    let forged = |seq: u64, sender: u32, payload: Payload| {
        WireUpdate {
            sender,
            seq,
            config_version: 0,
            payload,
            keyframe: None,
        }
        .encode_to_vec()
    };
    // refused when decoded: every receiver counts each of them
    let mut undecodable: Vec<Vec<u8>> = (0u8..50)
        .map(|i| vec![0xff, i, 0x00, 0xff, 0x13, i])
        .collect();
    undecodable.push(vec![0x0a; 70_000]);
    undecodable.push(forged(
        seq + 5,
        SENDER as u32 + 1,
        Payload::Projected(vec![f64::NAN]),
    ));
    undecodable.push(forged(seq + 5, 0, Payload::Projected(vec![1.0])));
    undecodable.push(forged(0, SENDER as u32 + 1, Payload::Projected(vec![1.0])));
    // decoded, then refused by the replica (or superseded by the real update of that seq)
    let ill_fitting = [
        forged(seq + 5, SENDER as u32 + 1, Payload::SignBit(true)),
        forged(
            seq + 6,
            SENDER as u32 + 1,
            Payload::Projected(vec![1.0, 2.0, 3.0]),
        ),
    ];
    let observer = harness.observer().expect("observer");
    let key = harness.keys().update(SENDER + 1);
    for bytes in undecodable.iter().chain(&ill_fitting) {
        observer
            .put(&key, bytes.clone())
            .congestion_control(CongestionControl::Block)
            .await
            .expect("put");
    }

    let expected = undecodable.len() as u64;
    harness
        .wait_until(
            |h| {
                receivers.iter().zip(&rejected_before).all(|(&k, &r)| {
                    h.telemetry(k)
                        .is_some_and(|t| t.updates_rejected >= r + expected)
                })
            },
            Duration::from_secs(10),
        )
        .await
        .unwrap_or_else(|_| {
            panic!(
                "the receivers did not count {expected} rejected updates: {:?}",
                receivers
                    .iter()
                    .map(|&k| harness.telemetry(k))
                    .collect::<Vec<_>>()
            )
        });
    let checks = harness
        .wait_replicas_agree(&all, Duration::from_secs(10))
        .await
        .expect("nodes answer");
    assert!(checks.iter().all(|c| c.agrees()), "{checks:?}");
    let now = harness.iteration(SENDER);
    harness
        .wait_until(|h| all.iter().all(|&k| h.iteration(k) >= now + 300), wait)
        .await
        .expect("the nodes keep iterating");
    let after = harness.mean_msd(&all, now..=now + 300).expect("telemetry");
    eprintln!(
        "{} undecodable and {} ill-fitting updates injected: network MSD {:.2} dB before, {:.2} dB after",
        undecodable.len(),
        ill_fitting.len(),
        db(before),
        db(after)
    );
    assert!(db(after) < db(before) + 2.0);
    let reports = harness.stop().await.expect("clean stop");
    for r in &reports {
        assert!(r.msd.is_some_and(f64::is_finite), "{r:?}");
        assert!(r.estimate.iter().all(|x| x.is_finite()), "{r:?}");
        if receivers.contains(&r.index) {
            assert!(r.malformed >= expected, "{r:?}");
        }
    }
}
