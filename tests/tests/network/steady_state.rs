//! Free-running, the 7-node paper network over zenoh reaches the simulator's steady-state MSD.
//!
//! How the MSD is averaged, on both sides the same way: the linear MSD `||w_o - w_i(t)||^2`
//! of every node at every iteration `t` of a window that starts well after convergence (from
//! each node's telemetry, one message per iteration), averaged over the window per node, then
//! over the nodes, then over the seeds; the simulator's network MSD curve, averaged over its
//! trials (the same seeds) and the same window. One iteration's MSD fluctuates by several dB,
//! so the window is long (1000+ iterations, many LMS time constants).
//!
//! Why the same seeds: a node with seed `S` draws exactly the observations and projections of
//! the simulator's trial `S` (common random numbers), so the comparison isolates what
//! networking changes (a free-running node combines with whatever its neighbours last sent,
//! not with their update of the same iteration). Different seeds would add the trial-to-trial
//! spread of the steady state (each trial draws its own noise levels), about ±1 dB for one
//! trial. The scenario's own 100-trial Monte-Carlo is checked too, with the same bound.

use std::sync::Arc;
use std::time::{Duration, Instant};

use diffusion_estimator::Scenario;
use diffusion_harness::{
    Harness, HarnessConfig, db, one_at_a_time, scheme_index, simulated_mean_msd,
};
use diffusion_node::Mode;

/// Nodes iterate at 2000 Hz: fast enough for a few thousand iterations per second of test,
/// slow enough that seven nodes keep the pace on two cores.
const RATE_HZ: f64 = 2000.0;

/// Runs `label` on `seeds` for `iterations` each; the networked and simulated mean MSD (dB)
/// over `window`.
async fn compare(label: &str, seeds: std::ops::RangeInclusive<u64>, iterations: u64, from: u64) {
    let _serial = one_at_a_time().await;
    let started = Instant::now();
    let scenario = Arc::new(Scenario::paper_fig3());
    let scheme = scheme_index(&scenario, label).expect("a scheme of paper-fig3");
    let nodes: Vec<usize> = (0..scenario.nodes()).collect();
    let window = from..=iterations;
    let mut networked = Vec::new();
    for seed in seeds.clone() {
        let mut config = HarnessConfig::new(
            format!("steady-{label}-{seed}"),
            scenario.clone(),
            scheme,
            seed,
        );
        config.mode = Mode::FreeRunning {
            rate_hz: Some(RATE_HZ),
        };
        config.iterations = Some(iterations);
        config.history = iterations as usize;
        let harness = Harness::start(config).await.expect("harness starts");
        harness
            .wait_finished(Duration::from_secs(120))
            .await
            .expect("every node does its iterations");
        let msd = harness
            .mean_msd(&nodes, window.clone())
            .expect("telemetry of every node in the window");
        let reports = harness.stop().await.expect("clean stop");
        for r in &reports {
            assert_eq!(r.iterations, iterations, "node {}", r.index + 1);
            assert!(r.msd.is_some_and(f64::is_finite), "node {}", r.index + 1);
            assert!(r.estimate.iter().all(|x| x.is_finite()));
        }
        eprintln!("{label} seed {seed}: networked {:.2} dB", db(msd));
        networked.push(msd);
    }
    let networked = db(networked.iter().sum::<f64>() / networked.len() as f64);
    let trials = seeds.end() - seeds.start() + 1;
    let same_seeds =
        db(
            simulated_mean_msd(&scenario, scheme, *seeds.start(), trials, window.clone())
                .expect("the scheme exists"),
        );
    let monte_carlo = db(
        simulated_mean_msd(&scenario, scheme, scenario.seed, 100, window.clone())
            .expect("the scheme exists"),
    );
    eprintln!(
        "{label}: iterations {window:?} of {trials} seeds at {RATE_HZ} Hz: networked {networked:.2} dB, \
         simulator (same seeds) {same_seeds:.2} dB, simulator (100 trials) {monte_carlo:.2} dB; {:.1} s",
        started.elapsed().as_secs_f64()
    );
    assert!(
        (networked - same_seeds).abs() < 1.0,
        "{label}: networked {networked:.2} dB vs simulator {same_seeds:.2} dB (same seeds)"
    );
    assert!(
        (networked - monte_carlo).abs() < 1.0,
        "{label}: networked {networked:.2} dB vs simulator {monte_carlo:.2} dB (100 trials)"
    );
}

/// `full` is within 1 dB of its steady state from about iteration 120.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn full_diffusion_reaches_the_simulated_steady_state() {
    compare("full", 1..=3, 1500, 500).await;
}

/// `reduced-dim-r1` (one real per update) settles by about iteration 220.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reduced_dimension_reaches_the_simulated_steady_state() {
    compare("reduced-dim-r1", 1..=3, 1700, 700).await;
}

/// `single-bit-projection` (one bit per update) settles by about iteration 1600.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn single_bit_projection_reaches_the_simulated_steady_state() {
    compare("single-bit-projection", 1..=3, 5000, 2500).await;
}

/// `single-bit-sign` needs about 4900 iterations to settle (sigma 0.01): two seeds of 12 000.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn single_bit_sign_reaches_the_simulated_steady_state() {
    compare("single-bit-sign", 1..=2, 12000, 7000).await;
}
