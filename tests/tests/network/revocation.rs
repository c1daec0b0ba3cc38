//! Revocation on the secured paper network, with two routers as a deployment runs them: the
//! control API revokes `node-3` while a second client also holds node 3's certificate (the
//! stolen one).
//!
//! - the PATCH is answered without waiting for node 3 (`outcome.revoked`);
//! - nodes 1, 2 and 5 stop counting node 3 in their combination;
//! - the routers close both links that hold `node-3` and refuse it on new ones: the stolen
//!   certificate gets no link again, nor does a fresh session with it;
//! - the six others keep converging, and a PATCH of theirs is applied by all six;
//! - taken back (`"revoked": []`), node 3 links again and counts again at its neighbours.

use std::sync::Arc;
use std::time::{Duration, Instant};

use diffusion_estimator::Scenario;
use diffusion_harness::{
    ApiOptions, Harness, HarnessConfig, Identity, Method, StatusCode, db, one_at_a_time,
    scheme_index,
};
use serde_json::json;

const WAIT: Duration = Duration::from_secs(60);

/// Whether node `k` (0-based) counts node `of` in its combination now.
async fn counts(h: &Harness, k: usize, of: usize) -> Option<bool> {
    let inspection = h.inspect(k, Duration::from_secs(5)).await.ok()?;
    inspection
        .replicas
        .iter()
        .find(|r| r.neighbour == of)
        .map(|r| r.live)
}

async fn linked(session: &zenoh::Session) -> bool {
    session.info().routers_zid().await.count() > 0
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_revoked_identity_is_shut_out_and_can_be_taken_back() {
    let _serial = one_at_a_time().await;
    let scenario = Arc::new(Scenario::paper_fig3());
    let certs = std::env::temp_dir().join(format!("diffusion-revocation-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&certs);
    let mut options = diffusion_security::CertOptions::new(scenario.nodes(), "revocation");
    options.routers = diffusion_harness::router_names(2);
    diffusion_security::generate(&certs, &options).expect("certificates");
    let scheme = scheme_index(&scenario, "reduced-dim-r1").expect("a scheme of paper-fig3");
    let mut config = HarnessConfig::new("revocation", scenario.clone(), scheme, 43);
    config.security = Some(certs.clone());
    config.routers = 2;
    config.control = Some(ApiOptions::default());
    let h = Harness::start(config)
        .await
        .expect("the secured harness starts");
    let all: Vec<usize> = (0..h.nodes()).collect();
    h.wait_until(|h| all.iter().all(|&k| h.iteration(k) >= 300), WAIT)
        .await
        .expect("the nodes iterate");
    let stolen = h
        .open_as(&Identity::Node(3))
        .await
        .expect("node-3 connects");
    assert!(linked(&stolen).await, "the stolen certificate links before");
    for k in [0, 1, 4] {
        assert_eq!(
            counts(&h, k, 2).await,
            Some(true),
            "node {} counts node 3",
            k + 1
        );
    }

    let asked = Instant::now();
    let r = h
        .api(
            Method::PATCH,
            "/v1/network",
            Some(json!({"revoked": ["node-3"]})),
            &[],
        )
        .await
        .expect("patch");
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    assert_eq!(r.body["outcome"]["revoked"], json!([3]), "{}", r.body);
    let answered = asked.elapsed();
    for k in [0, 1, 4] {
        let deadline = Instant::now() + Duration::from_secs(10);
        while counts(&h, k, 2).await != Some(false) {
            assert!(
                Instant::now() < deadline,
                "node {} still counts node 3",
                k + 1
            );
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }
    let dropped = asked.elapsed();
    let deadline = Instant::now() + Duration::from_secs(10);
    while linked(&stolen).await || h.router_of(2).await.is_some() {
        assert!(
            Instant::now() < deadline,
            "a link holding node-3 stayed open"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let closed = asked.elapsed();
    eprintln!(
        "revoked node-3: PATCH answered after {answered:?}, nodes 1, 2, 5 left it out after {dropped:?}, its links closed after {closed:?}"
    );
    // it stays out: the clients holding node-3 retry and are refused, a fresh session too
    tokio::time::sleep(Duration::from_secs(3)).await;
    assert!(
        !linked(&stolen).await,
        "the stolen certificate linked again"
    );
    assert!(h.router_of(2).await.is_none(), "node 3 linked again");
    match h.open_as(&Identity::Node(3)).await {
        Err(e) => eprintln!("a fresh session as node-3: refused ({e})"),
        Ok(s) => {
            tokio::time::sleep(Duration::from_secs(1)).await;
            assert!(!linked(&s).await, "a fresh session as node-3 got a link");
            let _ = s.close().await;
        }
    }
    let _ = stolen.close().await;

    // the six go on: a change is applied by each of them, and they converge
    let r = h
        .api(Method::PATCH, "/v1/network", Some(json!({"mu": 0.3})), &[])
        .await
        .expect("patch");
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    assert_eq!(
        r.body["outcome"]["applied"],
        json!([1, 2, 4, 5, 6, 7]),
        "{}",
        r.body
    );
    assert_eq!(r.body["network"]["revoked"], json!(["node-3"]));
    let honest: Vec<usize> = all.iter().copied().filter(|&k| k != 2).collect();
    let from = honest.iter().map(|&k| h.iteration(k)).max().unwrap_or(0) + 100;
    let to = from + 1000;
    h.wait_until(|h| honest.iter().all(|&k| h.iteration(k) >= to), WAIT)
        .await
        .expect("the six keep iterating");
    let six = db(h.mean_msd(&honest, from..=to).expect("telemetry"));
    eprintln!("the six without node 3: network MSD {six:.2} dB over {from}..={to}");
    assert!(six < -10.0, "the six did not converge: {six:.2} dB");

    // taken back: node 3's client, which kept retrying, links and counts again
    let r = h
        .api(
            Method::PATCH,
            "/v1/network",
            Some(json!({"revoked": []})),
            &[],
        )
        .await
        .expect("patch");
    assert!(
        r.status.is_success() || r.status == StatusCode::GATEWAY_TIMEOUT,
        "{}",
        r.text
    );
    let deadline = Instant::now() + Duration::from_secs(30);
    while !(h.router_of(2).await.is_some() && counts(&h, 0, 2).await == Some(true)) {
        assert!(Instant::now() < deadline, "node 3 did not come back");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    h.stop().await.expect("clean stop");
    let _ = std::fs::remove_dir_all(&certs);
}
