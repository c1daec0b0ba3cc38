//! A link is cut (no update and no resync crosses it, both ways) and healed: both ends keep
//! iterating during the cut and, once their silence exceeds `stale_after`, leave each other
//! out of the combination; after healing, the first update across the link is a gap, so each
//! end resyncs the other's replica and every replica agrees with its sender again.

use std::sync::Arc;
use std::time::{Duration, Instant};

use diffusion_estimator::Scenario;
use diffusion_harness::{Harness, HarnessConfig, db, scheme_index};
use diffusion_node::Mode;

/// 0-based ends of the link 2–4 of the paper graph.
const A: usize = 1;
const B: usize = 3;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cut_link_is_survived_and_resynced_after_healing() {
    let _serial = diffusion_harness::one_at_a_time().await;
    let started = Instant::now();
    let scenario = Arc::new(Scenario::paper_fig3());
    assert!(scenario.topology.are_linked(A, B));
    let scheme = scheme_index(&scenario, "single-bit-sign").expect("a scheme of paper-fig3");
    let mut config = HarnessConfig::new("partition", scenario.clone(), scheme, 5);
    config.mode = Mode::FreeRunning {
        rate_hz: Some(1000.0),
    };
    config.stale_after = Duration::from_millis(200);
    let harness = Harness::start(config).await.expect("harness starts");
    let n = harness.nodes();
    let all: Vec<usize> = (0..n).collect();
    let wait = Duration::from_secs(30);
    harness
        .wait_until(|h| all.iter().all(|&k| h.iteration(k) >= 300), wait)
        .await
        .expect("nodes iterate");
    let checks = harness
        .wait_replicas_agree(&[A, B], Duration::from_secs(5))
        .await
        .expect("nodes answer");
    assert!(
        checks.iter().all(|c| c.agrees()),
        "before the cut: {checks:?}"
    );

    harness.faults().cut(A, B);
    let cut_at = [harness.iteration(A), harness.iteration(B)];
    let resyncs_at_cut: Vec<u64> = [A, B]
        .iter()
        .map(|&k| harness.telemetry(k).map_or(0, |t| t.resyncs))
        .collect();
    // Both ends go on; after `stale_after` each leaves the other out.
    harness
        .wait_until(
            |h| h.iteration(A) >= cut_at[0] + 1000 && h.iteration(B) >= cut_at[1] + 1000,
            wait,
        )
        .await
        .expect("both ends keep iterating while cut");
    for (me, other) in [(A, B), (B, A)] {
        let check = harness
            .check_replicas(me, Duration::from_secs(2))
            .await
            .expect("node answers");
        assert!(
            check.not_live.contains(&other),
            "node {} still counts node {} while cut: {check:?}",
            me + 1,
            other + 1
        );
        assert!(check.mismatches.is_empty(), "{check:?}");
        let t = harness.telemetry(me).expect("telemetry");
        assert!(t.msd.is_some_and(f64::is_finite), "{t:?}");
    }
    let cut_msd = harness
        .mean_msd(
            &[A, B],
            cut_at[0].max(cut_at[1])..=cut_at[0].min(cut_at[1]) + 1000,
        )
        .expect("telemetry of both ends during the cut");

    harness.faults().heal(A, B);
    let checks = harness
        .wait_replicas_agree(&all, Duration::from_secs(10))
        .await
        .expect("nodes answer");
    assert!(
        checks.iter().all(|c| c.agrees()),
        "after healing: {checks:?}"
    );
    // the resyncs as the ends' telemetry tells them: a report may come up to a telemetry
    // period after the resync itself
    let resynced = |h: &Harness| {
        [A, B]
            .iter()
            .zip(&resyncs_at_cut)
            .all(|(&k, &at_cut)| h.telemetry(k).is_some_and(|t| t.resyncs > at_cut))
    };
    let _ = harness.wait_until(resynced, Duration::from_secs(5)).await;
    let resyncs_after: Vec<u64> = [A, B]
        .iter()
        .map(|&k| harness.telemetry(k).map_or(0, |t| t.resyncs))
        .collect();
    for i in 0..2 {
        assert!(
            resyncs_after[i] > resyncs_at_cut[i],
            "node {} did not resync after healing ({} -> {})",
            [A, B][i] + 1,
            resyncs_at_cut[i],
            resyncs_after[i]
        );
    }
    eprintln!(
        "link {}–{} cut at iterations {cut_at:?}; MSD of its ends during the cut {:.2} dB; \
         resyncs of the ends {resyncs_at_cut:?} -> {resyncs_after:?} after healing; {:.1} s",
        A + 1,
        B + 1,
        db(cut_msd),
        started.elapsed().as_secs_f64()
    );
    let reports = harness.stop().await.expect("clean stop");
    for r in &reports {
        assert!(r.msd.is_some_and(f64::is_finite), "{r:?}");
    }
}
