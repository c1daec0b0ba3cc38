//! The paper network secured as a deployment is: certificates generated into a temporary
//! directory (`diffusion_security::generate`, what `diffusion certs` runs), one in-process
//! zenoh router with TLS only, mutual TLS and the network's ACL, and every node, the observer
//! and the control service its clients, each with its own identity's certificate.
//!
//! - a session without a certificate gets no link; plaintext to the TLS port gets none either;
//! - a session holding node 3's certificate cannot put on `node/5/update` or on `config`: the
//!   message never reaches a node (node 5's neighbours count nothing malformed, no node counts
//!   a bad configuration);
//! - the observer decodes every node's updates, but what it puts is denied;
//! - the control API reconfigures the secured network (every node acknowledges);
//! - the network converges like the plaintext one: within 1 dB of the simulator's trial of the
//!   same seed.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use diffusion_estimator::Scenario;
use diffusion_harness::{
    ApiOptions, Harness, HarnessConfig, Identity, Method, StatusCode, db, one_at_a_time,
    scheme_index, simulated_mean_msd,
};
use diffusion_proto::WireUpdate;
use serde_json::json;

const WAIT: Duration = Duration::from_secs(60);

fn temp_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("diffusion-secured-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

async fn garbage(session: &zenoh::Session, key: &str) {
    // a put the ACL denies is dropped by the router, not refused to the sender
    let _ = session.put(key, vec![0xffu8, 0x13, 0x00, 0xff]).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_secured_network_keeps_strangers_and_impostors_out() {
    let _serial = one_at_a_time().await;
    let scenario = Arc::new(Scenario::paper_fig3());
    let certs = temp_dir("paper");
    let options = diffusion_security::CertOptions::new(scenario.nodes(), "secured");
    diffusion_security::generate(&certs, &options).expect("certificates");
    let scheme = scheme_index(&scenario, "reduced-dim-r1").expect("a scheme of paper-fig3");
    let seed = 41;
    let mut config = HarnessConfig::new("secured", scenario.clone(), scheme, seed);
    config.security = Some(certs.clone());
    config.control = Some(ApiOptions::default());
    let h = Harness::start(config)
        .await
        .expect("the secured harness starts");
    let n = h.nodes();
    let all: Vec<usize> = (0..n).collect();
    h.wait_until(|h| all.iter().all(|&k| h.iteration(k) >= 300), WAIT)
        .await
        .expect("the nodes iterate over TLS");
    let endpoint = h.endpoint().to_string();
    assert!(endpoint.starts_with("tls/"), "{endpoint}");

    // no certificate: no link (a client without TLS files, and plaintext to the TLS port)
    for connect in [endpoint.clone(), endpoint.replace("tls/", "tcp/")] {
        let mut c = zenoh::Config::default();
        c.insert_json5("mode", r#""client""#).expect("mode");
        c.insert_json5("scouting/multicast/enabled", "false")
            .expect("scouting");
        c.insert_json5("connect/endpoints", &json!([connect]).to_string())
            .expect("connect");
        match zenoh::open(c).await {
            Err(e) => eprintln!("no certificate, {connect}: refused ({e})"),
            Ok(s) => {
                let routers = s.info().routers_zid().await.count();
                assert_eq!(
                    routers, 0,
                    "{connect}: a session without a certificate got a link"
                );
                let _ = s.close().await;
            }
        }
    }

    // node 3's certificate: its own keys only
    let impostor = h
        .open_as(&Identity::Node(3))
        .await
        .expect("node-3 connects");
    let observer = h
        .open_as(&Identity::Observer)
        .await
        .expect("observer connects");
    let decoded: Arc<Vec<AtomicU64>> = Arc::new((0..n).map(|_| AtomicU64::new(0)).collect());
    let subscriber = {
        let decoded = decoded.clone();
        observer
            .declare_subscriber("diffusion/secured/node/*/update")
            .callback(move |sample| {
                if let Ok(u) = WireUpdate::decode(&sample.payload().to_bytes())
                    && let Some(c) = (u.sender as usize)
                        .checked_sub(1)
                        .and_then(|i| decoded.get(i))
                {
                    c.fetch_add(1, Ordering::Relaxed);
                }
            })
            .await
            .expect("the observer may subscribe")
    };
    for _ in 0..20 {
        garbage(&impostor, &h.keys().update(5)).await;
        garbage(&impostor, &h.keys().config()).await;
        garbage(&observer, &h.keys().update(1)).await;
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    let counts: Vec<u64> = decoded.iter().map(|c| c.load(Ordering::Relaxed)).collect();
    eprintln!("updates the observer decoded per node in ~1 s: {counts:?}");
    assert!(counts.iter().all(|&c| c > 50), "{counts:?}");
    drop(subscriber);

    // the control service reconfigures the secured network
    let r = h
        .api(Method::PATCH, "/v1/network", Some(json!({"mu": 0.3})), &[])
        .await
        .expect("patch");
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    assert_eq!(r.body["outcome"]["applied"], json!([1, 2, 3, 4, 5, 6, 7]));

    // converged like the plaintext network
    let from = all.iter().map(|&k| h.iteration(k)).max().unwrap_or(0) + 200;
    let to = from + 1500;
    h.wait_until(|h| all.iter().all(|&k| h.iteration(k) >= to), WAIT)
        .await
        .expect("the nodes keep iterating");
    let secured = db(h.mean_msd(&all, from..=to).expect("telemetry"));
    let simulated = db(simulated_mean_msd(&scenario, scheme, seed, 1, from..=to).expect("sim"));
    eprintln!(
        "secured: network MSD {secured:.2} dB over {from}..={to}, simulator {simulated:.2} dB"
    );
    assert!(
        (secured - simulated).abs() < 1.0,
        "secured {secured:.2} dB vs simulated {simulated:.2} dB"
    );
    let _ = impostor.close().await;
    let _ = observer.close().await;
    let reports = h.stop().await.expect("clean stop");
    let neighbours_of = |k: usize| scenario.topology.neighbours(k).to_vec();
    for r in &reports {
        assert_eq!(
            r.bad_configs,
            0,
            "node {}: a denied config arrived: {r:?}",
            r.index + 1
        );
        if neighbours_of(4).contains(&r.index) || neighbours_of(0).contains(&r.index) {
            assert_eq!(
                r.malformed,
                0,
                "node {}: a denied put arrived: {r:?}",
                r.index + 1
            );
        }
        assert_eq!(r.config_version, 1, "node {}", r.index + 1);
    }
    let _ = std::fs::remove_dir_all(&certs);
}
