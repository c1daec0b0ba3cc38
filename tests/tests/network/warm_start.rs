//! A node restarted into a running network starts from its neighbours' estimates (their
//! latest snapshots, `state?rejoin=<me>`), not from zero, and its first update's keyframe
//! hands its neighbours a warm replica of it: with the resilient combination on (a
//! deployment's default) they do not leave it out while it would otherwise re-converge.
//!
//! single-bit-sign at 1000 Hz, `{exclude = 1, window = 100}`: node 4 (neighbours 2, 5, 6)
//! killed and restarted. Its first reported MSD is near the network's, not the +8 dB of a
//! start from zero, and its neighbours' exclusions over its first 1000 iterations stay a
//! small fraction of what a cold start costs. Measured (2026-12-24): warm, −17.15 dB at its
//! iteration 1 (the others −18.92 dB) and 189 exclusions at its 3 neighbours; the same run
//! started cold, +3.35 dB and 3 131 (each neighbour left it out for its whole first 1000).

use std::sync::Arc;
use std::time::Duration;

use diffusion_estimator::Scenario;
use diffusion_estimator::resilience::Resilience;
use diffusion_harness::{Harness, HarnessConfig, db, scheme_index};
use diffusion_node::Mode;

/// 0-based: node 4.
const VICTIM: usize = 3;

fn exclusions(h: &Harness, ks: &[usize]) -> u64 {
    ks.iter()
        .map(|&k| h.telemetry(k).map_or(0, |t| t.exclusions))
        .sum()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restarted_node_starts_from_its_neighbours_and_is_not_left_out() {
    let _serial = diffusion_harness::one_at_a_time().await;
    let mut scenario = Scenario::paper_fig3();
    let scheme = scheme_index(&scenario, "single-bit-sign").expect("a scheme of paper-fig3");
    scenario.schemes[scheme].resilience = Resilience {
        exclude: 1,
        window: 100,
    };
    let scenario = Arc::new(scenario);
    let mut config = HarnessConfig::new("warm-start", scenario.clone(), scheme, 17);
    config.mode = Mode::FreeRunning {
        rate_hz: Some(1000.0),
    };
    let mut h = Harness::start(config).await.expect("harness starts");
    let n = h.nodes();
    let others: Vec<usize> = (0..n).filter(|&k| k != VICTIM).collect();
    let neighbours = scenario.topology.neighbours(VICTIM).to_vec();
    let wait = Duration::from_secs(30);
    h.wait_until(|h| (0..n).all(|k| h.iteration(k) >= 3000), wait)
        .await
        .expect("converges");
    h.kill(VICTIM).await.expect("stops");
    let killed_at = h.iteration(others[0]);
    h.wait_until(
        |h| others.iter().all(|&k| h.iteration(k) >= killed_at + 300),
        wait,
    )
    .await
    .expect("the others go on");
    let network = db(h
        .mean_msd(&others, killed_at + 100..=killed_at + 300)
        .expect("telemetry of the others"));
    let before = exclusions(&h, &neighbours);
    h.restart(VICTIM).await.expect("restarts");
    h.wait_until(|h| h.iteration(VICTIM) >= 1000, wait)
        .await
        .expect("the restarted node iterates");
    // the neighbours' telemetry of the same stretch
    let now = h.iteration(others[0]);
    h.wait_until(|h| others.iter().all(|&k| h.iteration(k) >= now + 50), wait)
        .await
        .expect("the others report");
    let left_out = exclusions(&h, &neighbours) - before;
    let history = h.history(VICTIM);
    let first = history
        .iter()
        .find(|(t, _)| *t <= 20)
        .map(|&(t, msd)| (t, db(msd)))
        .expect("the restarted node's first reports");
    eprintln!(
        "node 4 restarted: MSD {:.2} dB at its iteration {} (the others {network:.2} dB); its neighbours {:?} left someone out {left_out} times over its first ~1000 iterations",
        first.1,
        first.0,
        neighbours.iter().map(|k| k + 1).collect::<Vec<_>>()
    );
    // from zero it would be about ||w_o||^2: +8 dB
    assert!(
        first.1 < network + 6.0,
        "the restarted node started {:.2} dB, the network is at {network:.2} dB",
        first.1
    );
    // a cold start leaves it out at each of its 3 neighbours for most of its re-convergence
    assert!(
        left_out < 300,
        "its neighbours left someone out {left_out} times over its first 1000 iterations"
    );
    h.stop().await.expect("clean stop");
}
