//! 100 nodes of a random geometric network (m = 10) run free-running in one process, each on
//! its own zenoh session. A clique would be 4950 TCP links; the sessions are linked along the
//! graph's edges instead (plus one link each to the observer), which is all the nodes need:
//! peers do not relay, and a node exchanges messages only with its neighbours.
//!
//! Memory per node and iterations per second per node are measured and printed, never
//! asserted (they depend on the machine); what is asserted is correctness: every node does
//! its iterations, nothing is NaN, and the network converges to the simulator's steady state
//! for the same seed.

use std::sync::Arc;
use std::time::{Duration, Instant};

use diffusion_estimator::Scenario;
use diffusion_harness::{
    Harness, HarnessConfig, LinkPlan, db, rss_bytes, scheme_index, simulated_mean_msd,
};
use diffusion_node::Mode;

const SCENARIO: &str = r#"
name = "rgg-100"
iterations = 600
trials = 1
seed = 1

[topology]
kind = "random-geometric"
nodes = 100
radius = 0.2
seed = 7

[combination]
rule = "scaled-metropolis"
alpha = 0.1

[data]
dimension = 10
regressor_variance = 0.1
noise_scale = 0.1
beta = "uniform"
target = "gaussian"

[[scheme]]
name = "full"
mu = 0.3
"#;

const RATE_HZ: f64 = 200.0;
const ITERATIONS: u64 = 600;
/// Full diffusion settles in ~150 iterations (m = 10, mu 0.3, u variance 0.1).
const FROM: u64 = 300;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_hundred_node_network_runs_in_one_process() {
    let scenario = Arc::new(Scenario::from_toml(SCENARIO, "rgg-100", "rgg-100").expect("valid"));
    let n = scenario.nodes();
    let scheme = scheme_index(&scenario, "full").expect("full");
    let seed = 3;
    let mut config = HarnessConfig::new("scale", scenario.clone(), scheme, seed);
    config.mode = Mode::FreeRunning {
        rate_hz: Some(RATE_HZ),
    };
    config.iterations = Some(ITERATIONS);
    config.links = LinkPlan::Neighbours;
    config.history = ITERATIONS as usize;
    config.startup_timeout = Duration::from_secs(60);
    let rss_before = rss_bytes();
    let started = Instant::now();
    let harness = Harness::start(config).await.expect("harness starts");
    let startup = started.elapsed();
    harness
        .wait_until(
            |h| (0..n).all(|k| h.iteration(k) >= FROM),
            Duration::from_secs(120),
        )
        .await
        .expect("every node gets going");
    let rss_running = rss_bytes();
    harness
        .wait_finished(Duration::from_secs(180))
        .await
        .expect("every node does its iterations");
    let run = started.elapsed() - startup;
    let nodes: Vec<usize> = (0..n).collect();
    let msd = harness
        .mean_msd(&nodes, FROM..=ITERATIONS)
        .expect("telemetry of every node in the window");
    let reports = harness.stop().await.expect("clean stop");
    let elapsed = started.elapsed();

    let simulated = simulated_mean_msd(&scenario, scheme, seed, 1, FROM..=ITERATIONS)
        .expect("the scheme exists");
    let per_node = match (rss_before, rss_running) {
        (Some(a), Some(b)) => format!(
            "{:.2} MiB",
            b.saturating_sub(a) as f64 / n as f64 / 1048576.0
        ),
        _ => "unknown (no procfs)".into(),
    };
    eprintln!(
        "rgg-100 (mean degree {:.1}): startup {:.2} s, {ITERATIONS} iterations in {:.2} s = {:.0} it/s per node (paced at {RATE_HZ} Hz), \
         memory {per_node} per node (RSS delta / {n}), network MSD over {FROM}..={ITERATIONS} {:.2} dB (simulator, same seed: {:.2} dB); total {:.1} s",
        scenario.topology.mean_degree(),
        startup.as_secs_f64(),
        run.as_secs_f64(),
        ITERATIONS as f64 / run.as_secs_f64(),
        db(msd),
        db(simulated),
        elapsed.as_secs_f64()
    );
    assert_eq!(reports.len(), n);
    for r in &reports {
        assert_eq!(r.iterations, ITERATIONS, "node {}", r.index + 1);
        assert!(r.msd.is_some_and(f64::is_finite), "node {}", r.index + 1);
        assert!(r.estimate.iter().all(|x| x.is_finite()));
    }
    // converging: w starts at 0, so the MSD starts at E||w_o||^2 = m = 10 (+10 dB)
    assert!(db(msd) < 10.0 - 20.0, "not converging: {:.2} dB", db(msd));
    assert!(
        (db(msd) - db(simulated)).abs() < 1.0,
        "networked {:.2} dB vs simulator {:.2} dB",
        db(msd),
        db(simulated)
    );
}
