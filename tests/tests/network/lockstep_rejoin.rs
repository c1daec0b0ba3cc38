//! A node of a running *lockstep* network crashes and restarts: the others go on without it
//! while it is gone, and when it is back it joins at the round the network is at. Its
//! neighbours do not wait for its past updates (a round that did would time out, 2 s each),
//! its first update is a gap to them, repaired from its snapshot, and its own replicas are
//! rebuilt from theirs.
//!
//! Checked: the restarted node's first iteration is past the round the others were at when it
//! was restarted (it did not start again at 1); every node then does 500 more rounds; every
//! replica of every node equals its sender's snapshot at the same seq; no node's round timed
//! out after the restart (the victim's neighbours may lose the one round in which it died);
//! and the restarted node converges to the others' MSD.

use std::sync::Arc;
use std::time::Duration;

use diffusion_estimator::Scenario;
use diffusion_harness::{Harness, HarnessConfig, db, one_at_a_time, scheme_index};
use diffusion_node::Mode;

/// 0-based: node 4, the best connected of the paper graph (neighbours 2, 5 and 6).
const VICTIM: usize = 3;
/// Generous: CI machines are slow and loaded (a lockstep round takes under a millisecond
/// here; a round that timed out would take 2 s).
const WAIT: Duration = Duration::from_secs(90);
/// Rounds every node does after the restart.
const AFTER: u64 = 500;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restarted_node_rejoins_a_running_lockstep_network() {
    let _serial = one_at_a_time().await;
    let _ = tracing_subscriber::fmt()
        .with_env_filter("diffusion_node=info")
        .try_init();
    let scenario = Arc::new(Scenario::paper_fig3());
    // stateful: the replicas of and at the restarted node must be rebuilt, not just replaced
    let scheme = scheme_index(&scenario, "reduced-dim-r1").expect("a scheme of paper-fig3");
    let mut config = HarnessConfig::new("lockstep-rejoin", scenario.clone(), scheme, 13);
    config.mode = Mode::Lockstep;
    let mut h = Harness::start(config).await.expect("harness starts");
    let n = h.nodes();
    let all: Vec<usize> = (0..n).collect();
    let others: Vec<usize> = all.iter().copied().filter(|&k| k != VICTIM).collect();
    let neighbours = scenario.topology.neighbours(VICTIM).to_vec();

    h.wait_until(|h| all.iter().all(|&k| h.iteration(k) >= 300), WAIT)
        .await
        .expect("the network runs");
    let killed = h.kill(VICTIM).await.expect("node 4 stops");
    assert_eq!(killed.rounds_timed_out, 0, "node 4 before it died");
    // the others go on without it
    let at_kill = others.iter().map(|&k| h.iteration(k)).min().unwrap_or(0);
    h.wait_until(
        |h| others.iter().all(|&k| h.iteration(k) >= at_kill + 200),
        WAIT,
    )
    .await
    .expect("the others go on without node 4");

    let at_restart = others.iter().map(|&k| h.iteration(k)).min().unwrap_or(0);
    h.restart(VICTIM).await.expect("node 4 restarts");
    h.wait_until(
        |h| all.iter().all(|&k| h.iteration(k) >= at_restart + AFTER),
        WAIT,
    )
    .await
    .expect("every node does 500 more rounds after the restart");
    let first = h.history(VICTIM).first().map(|p| p.0).unwrap_or(0);
    assert!(
        first > at_restart,
        "node 4's first iteration after the restart is {first}: it did not join at the network's round (the others were at {at_restart})"
    );

    let checks = h
        .wait_replicas_agree(&all, Duration::from_secs(20))
        .await
        .expect("inspections");
    for c in &checks {
        assert!(c.agrees(), "node {}: {c:?}", c.node + 1);
    }
    let late = at_restart + AFTER - 200..=at_restart + AFTER;
    let victim = h.mean_msd(&[VICTIM], late.clone()).expect("node 4's MSD");
    let rest = h.mean_msd(&others, late).expect("the others' MSD");
    let reports = h.stop().await.expect("clean stop");

    eprintln!(
        "node 4 killed at round {at_kill}, restarted at {at_restart}, joined at {first}; late MSD: node 4 {:.2} dB, the others {:.2} dB; rounds timed out per node: {:?}",
        db(victim),
        db(rest),
        reports
            .iter()
            .map(|r| r.rounds_timed_out)
            .collect::<Vec<_>>()
    );
    assert!(
        (db(victim) - db(rest)).abs() < 3.0,
        "node 4 {:.2} dB, the others {:.2} dB",
        db(victim),
        db(rest)
    );
    for r in &reports {
        let k = r.index;
        let allowed = u64::from(neighbours.contains(&k));
        assert!(
            r.rounds_timed_out <= allowed,
            "node {}: {} rounds timed out (at most {allowed}: the round node 4 died in)",
            k + 1,
            r.rounds_timed_out
        );
    }
}
