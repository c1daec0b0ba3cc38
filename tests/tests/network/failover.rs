//! No single point of failure: the paper network secured with two routers in a mesh
//! (`router-a`, `router-b`, each enforcing the ACL on its own clients, linked to each other
//! over mutual TLS), every client listing both, the nodes spread over them.
//!
//! - Router a stops: every node that was on it links again through router b, the network
//!   MSD over the outage stays within 3 dB of its steady state, the nodes resync at most once
//!   per neighbour (no storm), and a PATCH made during the outage is applied by all 7.
//! - Both routers stop: the nodes keep adapting alone (they iterate, every estimate finite, no
//!   node exits). One router back: every node links again and cooperates (its updates
//!   received grow again).
//!
//! The times are printed, not asserted beyond generous bounds: the benchmark
//! (`bench/network`, `failoverbench`) measures them.

use std::sync::Arc;
use std::time::{Duration, Instant};

use diffusion_estimator::Scenario;
use diffusion_harness::{
    ApiOptions, Harness, HarnessConfig, Method, StatusCode, db, one_at_a_time, router_names,
    scheme_index,
};
use serde_json::json;

const WAIT: Duration = Duration::from_secs(60);
/// A bound on relinking far above what it takes (a lockout took minutes).
const RELINK_BOUND: Duration = Duration::from_secs(15);

fn temp_dir(name: &str) -> std::path::PathBuf {
    let dir =
        std::env::temp_dir().join(format!("diffusion-failover-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Waits until every node is linked to a router accepted by `ok`; the time it took.
async fn wait_linked(h: &Harness, ok: impl Fn(usize) -> bool, bound: Duration) -> Duration {
    let started = Instant::now();
    loop {
        let mut all = true;
        for k in 0..h.nodes() {
            if !h.router_of(k).await.is_some_and(&ok) {
                all = false;
                break;
            }
        }
        if all && h.observer_linked().await {
            return started.elapsed();
        }
        assert!(
            started.elapsed() < bound,
            "not every node relinked within {bound:?}"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

fn resyncs(h: &Harness) -> Vec<u64> {
    (0..h.nodes())
        .map(|k| h.telemetry(k).map_or(0, |t| t.resyncs))
        .collect()
}

fn received(h: &Harness) -> Vec<u64> {
    (0..h.nodes())
        .map(|k| h.telemetry(k).map_or(0, |t| t.updates_received))
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_router_lost_costs_a_short_gap_and_all_lost_costs_only_cooperation() {
    let _serial = one_at_a_time().await;
    let scenario = Arc::new(Scenario::paper_fig3());
    let certs = temp_dir("mesh");
    let mut options = diffusion_security::CertOptions::new(scenario.nodes(), "failover");
    options.routers = router_names(2);
    diffusion_security::generate(&certs, &options).expect("certificates");
    // stateful: a gap is repaired by a resync, so a storm of them would show
    let scheme = scheme_index(&scenario, "reduced-dim-r1").expect("a scheme of paper-fig3");
    let mut config = HarnessConfig::new("failover", scenario.clone(), scheme, 23);
    config.security = Some(certs.clone());
    config.routers = 2;
    config.control = Some(ApiOptions::default());
    let mut h = Harness::start(config).await.expect("the harness starts");
    let n = h.nodes();
    let all: Vec<usize> = (0..n).collect();
    h.wait_until(|h| all.iter().all(|&k| h.iteration(k) >= 1500), WAIT)
        .await
        .expect("the nodes iterate over two routers");
    let mut on_a = Vec::new();
    for k in 0..n {
        let r = h.router_of(k).await.expect("every node has a router");
        if r == 0 {
            on_a.push(k + 1);
        }
    }
    eprintln!("nodes on router a: {on_a:?}; the others on router b");
    assert!(
        !on_a.is_empty() && on_a.len() < n,
        "the nodes are spread over both routers: {on_a:?}"
    );
    let steady = h.mean_msd(&all, 500..=1500).expect("telemetry");

    // router a goes
    let before = resyncs(&h);
    let killed_at = all.iter().map(|&k| h.iteration(k)).max().unwrap_or(0);
    h.kill_router(0).await.expect("router a stops");
    let relinked = wait_linked(&h, |r| r == 1, RELINK_BOUND).await;
    eprintln!(
        "router a stopped: every node and the observer linked through router b after {:.0} ms",
        relinked.as_secs_f64() * 1e3
    );
    // a PATCH made during the outage reaches every node
    let r = h
        .api(Method::PATCH, "/v1/network", Some(json!({"mu": 0.25})), &[])
        .await
        .expect("the API answers");
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    assert_eq!(
        r.body["outcome"]["applied"],
        json!((1..=n).collect::<Vec<_>>()),
        "{}",
        r.text
    );
    h.wait_until(
        |h| all.iter().all(|&k| h.iteration(k) >= killed_at + 1500),
        WAIT,
    )
    .await
    .expect("the nodes iterate through router b");
    let outage = h
        .mean_msd(&all, killed_at..=killed_at + 1500)
        .expect("telemetry over the outage");
    let after = resyncs(&h);
    let degrees: Vec<u64> = (0..n)
        .map(|k| scenario.topology.neighbours(k).len() as u64)
        .collect();
    eprintln!(
        "network MSD {:.2} dB steady, {:.2} dB over the outage; resyncs during it {:?} (degrees {degrees:?})",
        db(steady),
        db(outage),
        after
            .iter()
            .zip(&before)
            .map(|(a, b)| a - b)
            .collect::<Vec<_>>()
    );
    assert!(
        db(outage) < db(steady) + 3.0,
        "the outage cost more than 3 dB: {:.2} -> {:.2} dB",
        db(steady),
        db(outage)
    );
    for k in 0..n {
        let during = after[k] - before[k];
        assert!(
            during <= degrees[k] + 1,
            "node {}: {during} resyncs for one failover (degree {})",
            k + 1,
            degrees[k]
        );
    }

    // router a back; then both routers down: the nodes adapt alone
    h.restart_router(0).await.expect("router a restarts");
    h.kill_router(0).await.expect("router a stops");
    h.kill_router(1).await.expect("router b stops");
    let alone_from: Vec<u64> = all.iter().map(|&k| h.iteration(k)).collect();
    tokio::time::sleep(Duration::from_secs(5)).await;
    for (k, &from) in alone_from.iter().enumerate() {
        assert!(
            h.is_running(k) && !h.is_finished(k),
            "node {} exited",
            k + 1
        );
        let inspection = h
            .inspect(k, Duration::from_secs(2))
            .await
            .expect("inspects");
        assert!(
            inspection.iteration > from + 1000,
            "node {} stopped adapting without routers: {} -> {}",
            k + 1,
            from,
            inspection.iteration
        );
    }
    // one router back: every node links again and cooperates
    let back = Instant::now();
    h.restart_router(1).await.expect("router b restarts");
    wait_linked(&h, |r| r == 1, RELINK_BOUND).await;
    let linked = back.elapsed();
    let heard = received(&h);
    h.wait_until(
        |h| {
            (0..n).all(|k| {
                h.telemetry(k)
                    .is_some_and(|t| t.updates_received > heard[k])
            })
        },
        RELINK_BOUND,
    )
    .await
    .expect("the nodes cooperate again");
    for k in 0..n {
        let t = h.telemetry(k).expect("telemetry again");
        assert!(
            t.estimate.iter().all(|v| v.is_finite()) && t.msd.is_some_and(f64::is_finite),
            "node {}: {t:?}",
            k + 1
        );
    }
    eprintln!(
        "both routers down 5 s: the nodes adapted alone; router b back: every node linked after {:.0} ms and cooperating after {:.0} ms",
        linked.as_secs_f64() * 1e3,
        back.elapsed().as_secs_f64() * 1e3
    );
    let reports = h.stop().await.expect("every node stops cleanly");
    assert_eq!(reports.len(), n);
    let _ = std::fs::remove_dir_all(&certs);
}
