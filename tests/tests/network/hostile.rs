//! Well-formed lies on a plaintext network, sent by a zenoh session that is not a node (the
//! observer here; any client that reaches the router in a deployment without the ACL):
//!
//! - a `NetworkConfig` with `mu = 5` on every node (stable in the mean, divergent in the mean
//!   square) and one with version `u64::MAX` (a takeover): no node switches;
//! - an update claiming sender 3 on node 2's key, and one of node 2 with values of `1e6`: refused;
//! - keyframes of node 2 with a huge seq (`2^63`, and two million past the last one): refused,
//!   the replicas are not frozen;
//! - a rogue queryable on `node/2/state` answering resyncs with a far-ahead snapshot, or one
//!   naming node 3: never taken (the real answer is);
//! - forged acks naming `u64::MAX` for a hung node: the PATCH is answered 504 naming it, not
//!   "applied"; forged telemetry (an estimate of `1e9`): `/healthz` says `degraded`.
//!
//! Meanwhile node 2's updates are lost at 10 % (resyncs happen while the rogue queryable
//! answers), and the network MSD over the window after the attacks stays within 1 dB of the
//! simulator's trial of the same seed. The replicas agree with their senders afterwards.

use std::sync::Arc;
use std::time::Duration;

use diffusion_estimator::Scenario;
use diffusion_estimator::scheme::Payload;
use diffusion_harness::{
    ApiOptions, Harness, HarnessConfig, Method, StatusCode, db, one_at_a_time, scheme_index,
    simulated_mean_msd,
};
use diffusion_proto::{Snapshot, WireUpdate, pb};
use prost::Message;
use serde_json::json;
use zenoh::qos::CongestionControl;

/// 0-based: node 2, whose updates nodes 1, 3 and 4 follow.
const SENDER: usize = 1;
/// 0-based: node 4, hung during the PATCH.
const HUNG: usize = 3;
const WAIT: Duration = Duration::from_secs(60);

fn update(sender: u32, seq: u64, payload: Payload, keyframe: Option<Vec<f64>>) -> Vec<u8> {
    WireUpdate {
        sender,
        seq,
        config_version: 0,
        payload,
        keyframe,
    }
    .encode_to_vec()
}

async fn put(session: &zenoh::Session, key: &str, bytes: Vec<u8>) {
    session
        .put(key, bytes)
        .congestion_control(CongestionControl::Block)
        .await
        .expect("put");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn well_formed_lies_are_refused_and_change_nothing() {
    let _serial = one_at_a_time().await;
    let scenario = Arc::new(Scenario::paper_fig3());
    let scheme = scheme_index(&scenario, "reduced-dim-r1").expect("a scheme of paper-fig3");
    let seed = 21;
    let mut config = HarnessConfig::new("hostile", scenario.clone(), scheme, seed);
    config.history = 8192;
    config.control = Some(ApiOptions {
        apply_timeout: Duration::from_millis(1500),
        ..ApiOptions::default()
    });
    let h = Harness::start(config).await.expect("harness starts");
    let n = h.nodes();
    let all: Vec<usize> = (0..n).collect();
    let receivers = scenario.topology.neighbours(SENDER).to_vec();
    h.wait_until(|h| all.iter().all(|&k| h.iteration(k) >= 500), WAIT)
        .await
        .expect("runs");
    let observer = h.observer().expect("observer").clone();
    let keys = h.keys().clone();
    for &r in &receivers {
        h.faults().set_drop(SENDER, r, 0.1);
    }

    // A rogue state queryable for node 2: a far-ahead snapshot, and one naming node 3.
    let rogue = observer
        .declare_queryable(keys.state(SENDER + 1))
        .callback(move |query| {
            let ahead = Snapshot {
                sender: SENDER as u32 + 1,
                seq: 1 << 47,
                config_version: 0,
                replica: vec![3.0; 6],
            };
            let other = Snapshot {
                sender: 3,
                ..ahead.clone()
            };
            let key = query.key_expr().clone();
            tokio::spawn(async move {
                let _ = query.reply(key.clone(), ahead.encode_to_vec()).await;
                let _ = query.reply(key, other.encode_to_vec()).await;
            });
        })
        .await
        .expect("rogue queryable");

    // Forged configurations: mean-square unstable, and a takeover version.
    let current = h.control_state().expect("control").current();
    let mut unstable = diffusion_control::to_proto(&current);
    unstable.version = 1;
    unstable.mu = vec![5.0; n];
    let mut takeover = diffusion_control::to_proto(&current);
    takeover.version = u64::MAX;
    put(&observer, &keys.config(), unstable.encode_to_vec()).await;
    put(&observer, &keys.config(), takeover.encode_to_vec()).await;

    // Forged updates of node 2.
    let seq = h.iteration(SENDER);
    let node2 = keys.update(SENDER + 1);
    for lie in [
        // another sender on node 2's key
        update(3, seq + 5, Payload::Projected(vec![1e6]), None),
        // node 2 with a huge value
        update(
            SENDER as u32 + 1,
            seq + 5,
            Payload::Projected(vec![1e6]),
            None,
        ),
        // keyframes far ahead: 2^63, and two million past the last one
        update(
            SENDER as u32 + 1,
            1 << 63,
            Payload::Projected(vec![0.1]),
            Some(vec![0.5; 6]),
        ),
        update(
            SENDER as u32 + 1,
            seq + 2_000_000,
            Payload::Projected(vec![0.1]),
            Some(vec![0.5; 6]),
        ),
    ] {
        put(&observer, &node2, lie).await;
    }

    // The window after the attacks, against the simulator's trial of the same seed.
    let from = h.iteration(SENDER) + 200;
    let to = from + 1500;
    h.wait_until(|h| all.iter().all(|&k| h.iteration(k) >= to), WAIT)
        .await
        .expect("the nodes keep iterating");
    drop(rogue);
    for &r in &receivers {
        h.faults().set_drop(SENDER, r, 0.0);
    }
    let attacked = db(h.mean_msd(&all, from..=to).expect("telemetry"));
    let simulated = db(simulated_mean_msd(&scenario, scheme, seed, 1, from..=to).expect("sim"));
    eprintln!(
        "under attack: network MSD {attacked:.2} dB over {from}..={to}, simulator {simulated:.2} dB"
    );
    assert!(
        (attacked - simulated).abs() < 1.0,
        "attacked {attacked:.2} dB vs simulated {simulated:.2} dB"
    );
    for k in &all {
        let t = h.telemetry(*k).expect("telemetry");
        assert_eq!(t.config_version, 0, "node {} switched: {t:?}", k + 1);
        assert!(t.estimate.iter().all(|x| x.is_finite() && x.abs() < 100.0));
    }
    let checks = h
        .wait_replicas_agree(&all, Duration::from_secs(20))
        .await
        .expect("nodes answer");
    assert!(checks.iter().all(|c| c.agrees()), "{checks:?}");

    // Forged acks and telemetry for a hung node while a change is distributed.
    h.faults().freeze(HUNG);
    tokio::time::sleep(Duration::from_millis(100)).await;
    let forger = {
        let (observer, keys) = (observer.clone(), keys.clone());
        tokio::spawn(async move {
            let ack = pb::ConfigAck {
                node: HUNG as u32 + 1,
                version: u64::MAX,
                seq: 1,
            };
            let telemetry = pb::Telemetry {
                sender: HUNG as u32 + 1,
                seq: 1 << 40,
                config_version: u64::MAX,
                estimate: vec![1e9; 6],
                msd: Some(1e-9),
                ..Default::default()
            };
            for _ in 0..40 {
                put(&observer, &keys.ack(HUNG + 1), ack.encode_to_vec()).await;
                put(
                    &observer,
                    &keys.telemetry(HUNG + 1),
                    telemetry.encode_to_vec(),
                )
                .await;
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        })
    };
    tokio::time::sleep(Duration::from_millis(200)).await;
    let health = h
        .api(Method::GET, "/healthz", None, &[])
        .await
        .expect("healthz");
    assert_eq!(health.body["status"], "degraded", "{}", health.text);
    assert!(health.text.contains("node 4"), "{}", health.text);
    let r = h
        .api(Method::PATCH, "/v1/network", Some(json!({"mu": 0.3})), &[])
        .await
        .expect("patch");
    assert_eq!(r.status, StatusCode::GATEWAY_TIMEOUT, "{}", r.text);
    assert_eq!(r.body["error"]["pending"], json!([HUNG + 1]), "{}", r.text);
    assert_eq!(r.body["error"]["version"], 1, "{}", r.text);
    forger.await.expect("forger");
    h.faults().thaw(HUNG);
    h.wait_until(
        |h| {
            all.iter()
                .all(|&k| h.telemetry(k).is_some_and(|t| t.config_version == 1))
        },
        WAIT,
    )
    .await
    .expect("every node runs version 1");
    // the next change is numbered 2, not past u64::MAX
    let r = h
        .api(Method::PATCH, "/v1/network", Some(json!({"mu": 0.3})), &[])
        .await
        .expect("patch");
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    assert_eq!(r.body["version"], 2, "{}", r.text);

    let reports = h.stop().await.expect("clean stop");
    for r in &reports {
        assert!(r.bad_configs >= 2, "node {}: {r:?}", r.index + 1);
        assert_eq!(r.config_version, 2, "node {}", r.index + 1);
        if receivers.contains(&r.index) {
            assert!(r.forged >= 1, "node {}: {r:?}", r.index + 1);
            assert!(r.counters.implausible >= 2, "node {}: {r:?}", r.index + 1);
        }
    }
}
