//! A node crashes mid-run (its task is cancelled and its session closed: its liveliness token
//! goes): the others keep iterating and stay converged, its neighbours renormalize without it.
//! It restarts from scratch on the same endpoint: it resyncs its neighbours' replicas, its
//! neighbours follow it from its update 1 again, every replica agrees with its sender, and it
//! converges to the others' MSD.

use std::sync::Arc;
use std::time::{Duration, Instant};

use diffusion_estimator::Scenario;
use diffusion_harness::{Harness, HarnessConfig, db, scheme_index};
use diffusion_node::Mode;

/// 0-based: node 4, the best connected of the paper graph (neighbours 2, 5 and 6).
const VICTIM: usize = 3;
/// Iterations of each phase at 1000 Hz, and where the MSD window of a phase starts.
const LIFE: u64 = 1000;
const SETTLED: u64 = 400;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_crashed_node_leaves_the_others_running_and_rejoins_after_restart() {
    let _serial = diffusion_harness::one_at_a_time().await;
    let started = Instant::now();
    let scenario = Arc::new(Scenario::paper_fig3());
    // stateful: the replicas of and at the restarted node must be rebuilt, not just replaced
    let scheme = scheme_index(&scenario, "reduced-dim-r1").expect("a scheme of paper-fig3");
    let mut config = HarnessConfig::new("crash", scenario.clone(), scheme, 11);
    config.mode = Mode::FreeRunning {
        rate_hz: Some(1000.0),
    };
    let mut harness = Harness::start(config).await.expect("harness starts");
    let n = harness.nodes();
    let others: Vec<usize> = (0..n).filter(|&k| k != VICTIM).collect();
    let victim_neighbours = scenario.topology.neighbours(VICTIM).to_vec();
    let wait = Duration::from_secs(30);

    // Converged (reduced-dim-r1 settles by ~220): the MSDs before the crash.
    harness
        .wait_until(|h| (0..n).all(|k| h.iteration(k) >= LIFE), wait)
        .await
        .expect("converges");
    let before = harness
        .mean_msd(&others, SETTLED..=LIFE)
        .expect("telemetry of the others");
    let victim_before = harness
        .mean_msd(&[VICTIM], SETTLED..=LIFE)
        .expect("telemetry of the victim");

    let report = harness
        .kill(VICTIM)
        .await
        .expect("the victim stops cleanly");
    let killed_at = harness.iteration(others[0]);
    eprintln!(
        "killed node {} at its iteration {}; the others at ~{killed_at}",
        VICTIM + 1,
        report.iterations
    );

    // The others go on and their MSD stays where it was.
    harness
        .wait_until(
            |h| others.iter().all(|&k| h.iteration(k) >= killed_at + LIFE),
            wait,
        )
        .await
        .expect("the others keep iterating");
    let during = harness
        .mean_msd(&others, killed_at + SETTLED..=killed_at + LIFE)
        .expect("telemetry of the others");
    assert!(harness.latest()[VICTIM].is_none());
    let now = harness
        .network_msd_db()
        .expect("every running node reported an MSD");
    assert!(now < -10.0, "network MSD of the running nodes {now:.2} dB");
    for &k in &victim_neighbours {
        let check = harness
            .check_replicas(k, Duration::from_secs(2))
            .await
            .expect("neighbour answers");
        assert!(
            check.not_live.contains(&VICTIM),
            "node {} still combines with the dead node: {check:?}",
            k + 1
        );
        assert!(check.mismatches.is_empty(), "{check:?}");
    }
    eprintln!(
        "others: {:.2} dB before the crash, {:.2} dB after it",
        db(before),
        db(during)
    );
    assert!(during.is_finite());
    assert!(
        db(during) < db(before) + 2.0,
        "the others degrade: {:.2} dB -> {:.2} dB",
        db(before),
        db(during)
    );

    // Restart: from scratch, it resyncs its neighbours and converges.
    harness.restart(VICTIM).await.expect("the victim restarts");
    let restarted_at = harness.iteration(others[0]);
    harness
        .wait_until(|h| h.iteration(VICTIM) >= LIFE, wait)
        .await
        .expect("the restarted node iterates");
    let others_now = harness.iteration(others[0]);
    let telemetry = harness
        .telemetry(VICTIM)
        .expect("telemetry of the restarted node");
    assert!(
        telemetry.resyncs > 0,
        "the restarted node never resynced: {telemetry:?}"
    );
    let victim_after = harness
        .mean_msd(&[VICTIM], SETTLED..=LIFE)
        .expect("telemetry of the restarted node");
    // the others over the same stretch of time
    let others_after = harness
        .mean_msd(&others, restarted_at + SETTLED..=others_now)
        .expect("telemetry of the others");
    eprintln!(
        "node {}: {:.2} dB over its iterations {SETTLED}..={LIFE} before the crash, {:.2} dB \
         over the same iterations after the restart ({} resyncs); the others {:.2} dB then; \
         {:.1} s",
        VICTIM + 1,
        db(victim_before),
        db(victim_after),
        telemetry.resyncs,
        db(others_after),
        started.elapsed().as_secs_f64()
    );
    // It started from w = 0 (MSD ~ ||w_o||^2, about +8 dB): converged means back at the
    // level of its first life (same node, same own observations: same seed, same t) and
    // near the others (the nodes differ by their noise levels, by up to ~2 dB here).
    assert!(
        (db(victim_after) - db(victim_before)).abs() < 2.0,
        "restarted node {:.2} dB vs {:.2} dB in its first life",
        db(victim_after),
        db(victim_before)
    );
    assert!(
        (db(victim_after) - db(others_after)).abs() < 3.0,
        "restarted node {:.2} dB vs the others {:.2} dB",
        db(victim_after),
        db(others_after)
    );
    // Replicas both ways across the restarted node's links agree with their senders.
    let mut involved = victim_neighbours.clone();
    involved.push(VICTIM);
    let checks = harness
        .wait_replicas_agree(&involved, Duration::from_secs(10))
        .await
        .expect("nodes answer");
    assert!(checks.iter().all(|c| c.agrees()), "{checks:?}");

    let reports = harness.stop().await.expect("clean stop");
    assert_eq!(reports.len(), n);
    for r in &reports {
        assert!(r.msd.is_some_and(f64::is_finite), "{r:?}");
    }
}

/// A crash-looping node, under 30% loss: killed and restarted at once (or after 50 ms),
/// several times, at various points of its neighbours' runs. Each time its neighbours must
/// notice that it is a new incarnation (its updates count from 1 again), or their replicas of
/// it would silently keep the old one's state; and the losses around the restart must be
/// repaired like any other. The loss stops before each check, so that every replica can be
/// compared at the same instant.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_node_restarted_at_once_is_followed_from_its_first_update() {
    let _serial = diffusion_harness::one_at_a_time().await;
    let scenario = Arc::new(Scenario::paper_fig3());
    let scheme = scheme_index(&scenario, "single-bit-sign").expect("a scheme of paper-fig3");
    let mut config = HarnessConfig::new("crash-loop", scenario.clone(), scheme, 12);
    config.mode = Mode::FreeRunning {
        rate_hz: Some(1000.0),
    };
    let mut harness = Harness::start(config).await.expect("harness starts");
    let n = harness.nodes();
    let all: Vec<usize> = (0..n).collect();
    let wait = Duration::from_secs(30);
    for round in 0..6u64 {
        harness.faults().set_drop_all(0.3);
        let target = harness.iteration(VICTIM) + 150;
        harness
            .wait_until(|h| h.iteration(VICTIM) >= target, wait)
            .await
            .expect("iterates");
        harness.kill(VICTIM).await.expect("stops");
        if round % 2 == 1 {
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        harness.restart(VICTIM).await.expect("restarts");
        // sometimes short of the old incarnation's last update, sometimes past it
        let target = 100 + round * 40;
        harness
            .wait_until(|h| h.iteration(VICTIM) >= target, wait)
            .await
            .expect("the restarted node iterates");
        harness.faults().set_drop_all(0.0);
        let checks = harness
            .wait_replicas_agree(&all, Duration::from_secs(10))
            .await
            .expect("nodes answer");
        assert!(
            checks.iter().all(|c| c.agrees()),
            "restart {round}: {checks:?}"
        );
    }
    let reports = harness.stop().await.expect("clean stop");
    assert_eq!(reports.len(), n);
    for r in &reports {
        assert!(r.msd.is_some_and(f64::is_finite), "{r:?}");
    }
}
