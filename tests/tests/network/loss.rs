//! Free-running with 1%, 10% and 30% of the updates lost on every link (receiver-side, as a
//! lost packet would be): no panic, no NaN; every replica that is not waiting for a resync
//! equals its sender's snapshot at the same seq, during the loss and, once it stops, all of
//! them; and at 10% loss the steady-state MSD is within 1 dB of the lossless run's.

use std::sync::Arc;
use std::time::{Duration, Instant};

use diffusion_estimator::Scenario;
use diffusion_harness::{Faults, Harness, HarnessConfig, db, one_at_a_time, scheme_index};
use diffusion_node::Mode;

/// A stateful scheme (a lost update leaves the NLMS reconstruction wrong until repaired)
/// that settles by about iteration 220.
const SCHEME: &str = "reduced-dim-r1";
const RATE_HZ: f64 = 2000.0;
const SEEDS: [u64; 2] = [1, 2];
/// The MSD window: converged from ~220; 1000 iterations to average the fluctuations.
const FROM: u64 = 600;
const TO: u64 = 1600;

struct Outcome {
    /// Mean MSD (linear) over the window, nodes and seeds.
    msd: f64,
    resyncs: u64,
    dropped: u64,
    /// Replicas compared with their sender's snapshot (all equal, or the test failed).
    compared: usize,
}

async fn run(loss: f64) -> Outcome {
    let _serial = one_at_a_time().await;
    let started = Instant::now();
    let scenario = Arc::new(Scenario::paper_fig3());
    let scheme = scheme_index(&scenario, SCHEME).expect("a scheme of paper-fig3");
    let nodes: Vec<usize> = (0..scenario.nodes()).collect();
    let mut out = Outcome {
        msd: 0.0,
        resyncs: 0,
        dropped: 0,
        compared: 0,
    };
    for seed in SEEDS {
        let mut config = HarnessConfig::new(
            format!("loss-{loss}-{seed}"),
            scenario.clone(),
            scheme,
            seed,
        );
        config.mode = Mode::FreeRunning {
            rate_hz: Some(RATE_HZ),
        };
        config.history = TO as usize * 2;
        let faults = Arc::new(Faults::default());
        faults.set_drop_all(loss);
        config.faults = faults;
        let harness = Harness::start(config).await.expect("harness starts");
        harness
            .wait_until(
                |h| nodes.iter().all(|&k| h.iteration(k) >= TO),
                Duration::from_secs(60),
            )
            .await
            .expect("every node gets through the window");
        // During the loss: replicas are repaired, never silently wrong.
        for _ in 0..5 {
            for &k in &nodes {
                let check = harness
                    .check_replicas(k, Duration::from_secs(2))
                    .await
                    .expect("node answers");
                assert!(
                    check.mismatches.is_empty(),
                    "loss {loss}: replica differs from its sender's snapshot: {check:?}"
                );
                out.compared += check.equal;
            }
        }
        let msd = harness
            .mean_msd(&nodes, FROM..=TO)
            .expect("telemetry of every node in the window");
        // The loss stops: every replica comes back to exact agreement.
        harness.faults().set_drop_all(0.0);
        let checks = harness
            .wait_replicas_agree(&nodes, Duration::from_secs(10))
            .await
            .expect("nodes answer");
        assert!(
            checks.iter().all(|c| c.agrees()),
            "loss {loss}: replicas after the loss stopped: {checks:?}"
        );
        out.compared += checks.iter().map(|c| c.equal).sum::<usize>();
        let reports = harness.stop().await.expect("clean stop");
        for r in &reports {
            assert!(r.msd.is_some_and(f64::is_finite), "loss {loss}: {r:?}");
            assert!(
                r.estimate.iter().all(|x| x.is_finite()),
                "loss {loss}: {r:?}"
            );
            out.resyncs += r.counters.resyncs;
            out.dropped += r.counters.updates_dropped;
        }
        eprintln!(
            "loss {loss} seed {seed}: {:.2} dB over {FROM}..={TO}",
            db(msd)
        );
        out.msd += msd / SEEDS.len() as f64;
    }
    eprintln!(
        "loss {loss}: {:.2} dB, {} updates lost, {} resyncs, {} replica comparisons; {:.1} s",
        db(out.msd),
        out.dropped,
        out.resyncs,
        out.compared,
        started.elapsed().as_secs_f64()
    );
    assert!(out.compared > 0);
    if loss > 0.0 {
        assert!(
            out.dropped > 0 && out.resyncs > 0,
            "loss {loss}: nothing lost?"
        );
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_percent_loss_is_repaired() {
    run(0.01).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn thirty_percent_loss_is_repaired() {
    let lossy = run(0.3).await;
    assert!(db(lossy.msd).is_finite());
}

/// The same seeds with and without loss: the data are the same, only the loss differs.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ten_percent_loss_keeps_the_steady_state_within_1_db() {
    let lossless = run(0.0).await;
    let lossy = run(0.1).await;
    let (a, b) = (db(lossless.msd), db(lossy.msd));
    eprintln!("steady state: lossless {a:.2} dB, 10% loss {b:.2} dB");
    assert!(
        (a - b).abs() < 1.0,
        "lossless {a:.2} dB, 10% loss {b:.2} dB"
    );
}
