//! The harness runs lockstep networks too: the 7-node paper network equals the simulator's
//! trial bit for bit, lossless and with 10% of the updates lost (each loss is resynced within
//! its round), and every replica agrees with its sender between rounds.

use std::sync::Arc;
use std::time::Duration;

use diffusion_estimator::Scenario;
use diffusion_estimator::sim::Trial;
use diffusion_harness::{Harness, HarnessConfig, scheme_index};
use diffusion_node::{Faults, Mode};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lockstep_through_the_harness_equals_the_simulator() {
    let scenario = Arc::new(Scenario::paper_fig3());
    let (seed, iterations) = (9, 200);
    let mut trial = Trial::new(&scenario, seed);
    let mut msd = vec![0.0; scenario.schemes.len()];
    for _ in 0..iterations {
        trial.step(&mut msd);
    }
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
