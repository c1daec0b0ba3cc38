//! Sensors on a secured network: `sensor-<k>` may put observations on `node/<k>/samples` and
//! nothing else, and node `k` takes them.
//!
//! One in-process router (TLS only, mutual TLS, the ACL generated from the network), nodes 2
//! and 3 running the `samples` source on their own sessions, and clients holding the sensors'
//! certificates, as `diffusion feed` is one:
//!
//! - `sensor-2` learns of node 2's subscriber (the ACL forwards it the declaration, so a
//!   publisher that waits for a subscriber does not wait forever) and every sample it puts on
//!   `node/2/samples` reaches node 2: node 2 iterates exactly once per sample;
//! - what `sensor-2` puts on `node/3/samples`, `node/2/update` and `config` never arrives: node
//!   3 iterates only on `sensor-3`'s samples, and the observer, which hears everything the
//!   router forwards, never sees `sensor-2`'s bytes on those keys;
//! - `sensor-2` reads nothing: its subscription on the whole network hears nothing, and its
//!   query of node 2's state gets no reply.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use diffusion_estimator::Scenario;
use diffusion_harness::{HarnessError, Identity, one_at_a_time, open_secured, scheme_index};
use diffusion_node::security::{Deployment, secured_config};
use diffusion_node::{Keys, Mode, NodeReport, NodeSpec, SourceSpec, loopback, run_node};
use diffusion_proto::Sample;
use tokio_util::sync::CancellationToken;
use zenoh::sample::Locality;

const NETWORK: &str = "sensed";
const WAIT: Duration = Duration::from_secs(20);

/// What the observer heard: messages per key, and how many carried `marker`.
#[derive(Default)]
struct Heard {
    per_key: HashMap<String, usize>,
    marked: HashMap<String, usize>,
}

/// A valid sample of dimension `m` for node `node`, `seq`.
fn sample(node: u32, seq: u64, m: usize) -> Sample {
    let u: Vec<f64> = (0..m)
        .map(|j| ((seq as f64) * 0.37 + j as f64).sin())
        .collect();
    let d = u.iter().sum::<f64>() * 0.5;
    Sample { node, seq, u, d }
}

async fn wait_for(what: &str, mut done: impl FnMut() -> bool) {
    let deadline = Instant::now() + WAIT;
    while !done() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sensor_feeds_its_own_node_and_nothing_else() {
    let _serial = one_at_a_time().await;
    let scenario = Arc::new(Scenario::paper_fig3());
    let (nodes, m) = (scenario.nodes(), scenario.dimension());
    let certs = std::env::temp_dir().join(format!("diffusion-sensor-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&certs);
    let mut options = diffusion_security::CertOptions::new(nodes, NETWORK);
    options.sensors = vec![2, 3];
    diffusion_security::generate(&certs, &options).expect("certificates");
    let deployment = Deployment {
        network: NETWORK,
        nodes,
        routers: &[],
    };
    let (router, endpoint) = loopback::open_on_free_port("tls", |listen| {
        secured_config(
            &certs,
            &Identity::ROUTER,
            deployment,
            &[listen.to_string()],
            &[],
        )
        .map_err(|e| HarnessError::Zenoh(e.to_string()))
    })
    .await
    .expect("the router opens");
    let connect = [endpoint.clone()];
    let keys = Keys::new(NETWORK);

    // the observer hears whatever the router forwards under the prefix
    let observer = open_secured(&certs, &Identity::Observer, deployment, &connect)
        .await
        .expect("observer");
    let marker = vec![0x5e, 0x45, 0x50, 0x53, 0x4f, 0x52, 0x2d, 0x32];
    let heard = Arc::new(Mutex::new(Heard::default()));
    let _everything = {
        let (heard, marker) = (heard.clone(), marker.clone());
        observer
            .declare_subscriber(format!("{}/**", keys.prefix()))
            .callback(move |s| {
                let key = s.key_expr().as_str().to_string();
                let bytes = s.payload().to_bytes();
                let mut h = heard.lock().unwrap_or_else(|e| e.into_inner());
                if *bytes == marker[..] || bytes.ends_with(&marker) {
                    *h.marked.entry(key.clone()).or_default() += 1;
                }
                *h.per_key.entry(key).or_default() += 1;
            })
            .await
            .expect("the observer subscribes")
    };

    // nodes 2 and 3 take samples, each on its own session as its own identity
    let scheme = scheme_index(&scenario, "full").expect("full");
    let stop = CancellationToken::new();
    let mut running = Vec::new();
    for k in [2, 3] {
        let session = open_secured(&certs, &Identity::Node(k), deployment, &connect)
            .await
            .expect("a node connects");
        let mut spec = NodeSpec::new(NETWORK, scenario.clone(), scheme, k - 1, 7);
        spec.source = SourceSpec::Samples;
        spec.mode = Mode::FreeRunning { rate_hz: None };
        spec.startup_timeout = Duration::from_millis(200);
        let token = stop.child_token();
        running.push(tokio::spawn(async move {
            let report = run_node(&session, spec, token).await;
            let _ = tokio::time::timeout(Duration::from_secs(3), session.close()).await;
            report
        }));
    }

    let sensor = open_secured(&certs, &Identity::Sensor(2), deployment, &connect)
        .await
        .expect("sensor-2 connects");
    let own = sensor
        .declare_publisher(keys.samples(2))
        .await
        .expect("publisher");
    // the ACL forwards node 2's subscriber to its sensor: a feed that waits for it starts
    let deadline = Instant::now() + WAIT;
    while !own.matching_status().await.is_ok_and(|s| s.matching()) {
        assert!(
            Instant::now() < deadline,
            "sensor-2 never learns of node 2's subscriber"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // what the router forwards to sensor-2 (its own puts, delivered locally, left out;
    // declared after the wait above, which it would otherwise satisfy)
    let snooped = Arc::new(Mutex::new(0usize));
    let _snoop = {
        let snooped = snooped.clone();
        sensor
            .declare_subscriber(format!("{}/**", keys.prefix()))
            .allowed_origin(Locality::Remote)
            .callback(move |_| *snooped.lock().unwrap_or_else(|e| e.into_inner()) += 1)
            .await
            .expect("a denied subscription is still declared locally")
    };
    let other = sensor
        .declare_publisher(keys.samples(3))
        .await
        .expect("publisher");
    const FED: u64 = 300;
    for seq in 1..=FED {
        own.put(sample(2, seq, m).encode_to_vec())
            .await
            .expect("put");
        // denied by the router: dropped there, never refused to the sender
        let _ = other.put(sample(3, seq, m).encode_to_vec()).await;
        let mut forged = sample(2, seq, m).encode_to_vec();
        forged.extend_from_slice(&marker);
        let _ = sensor.put(keys.samples(3), forged).await;
        let _ = sensor.put(keys.update(2), marker.clone()).await;
        let _ = sensor.put(keys.config(), marker.clone()).await;
        if seq % 50 == 0 {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }
    // no reading: a query of node 2's state gets no reply
    let replies = sensor
        .get(keys.state(2))
        .timeout(Duration::from_millis(800))
        .await
        .expect("get");
    let mut answered = 0;
    while let Ok(reply) = replies.recv_async().await {
        if reply.result().is_ok() {
            answered += 1;
        }
    }
    assert_eq!(answered, 0, "sensor-2 read node 2's state");

    // sensor-3 feeds node 3: the path works, so what node 3 did not get was denied
    let sensor3 = open_secured(&certs, &Identity::Sensor(3), deployment, &connect)
        .await
        .expect("sensor-3 connects");
    let third = sensor3
        .declare_publisher(keys.samples(3))
        .await
        .expect("publisher");
    let deadline = Instant::now() + WAIT;
    while !third.matching_status().await.is_ok_and(|s| s.matching()) {
        assert!(Instant::now() < deadline, "sensor-3 never learns of node 3");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    const THIRD: u64 = 40;
    for seq in 1..=THIRD {
        third
            .put(sample(3, seq, m).encode_to_vec())
            .await
            .expect("put");
    }
    let samples2 = keys.samples(2);
    let samples3 = keys.samples(3);
    wait_for("the observer to hear every legitimate sample", || {
        let h = heard.lock().unwrap_or_else(|e| e.into_inner());
        h.per_key.get(&samples2).copied().unwrap_or(0) >= FED as usize
            && h.per_key.get(&samples3).copied().unwrap_or(0) >= THIRD as usize
    })
    .await;
    tokio::time::sleep(Duration::from_millis(500)).await;

    stop.cancel();
    let mut reports: Vec<NodeReport> = Vec::new();
    for task in running {
        reports.push(
            task.await
                .expect("the node task")
                .expect("the node stops cleanly"),
        );
    }
    let (r2, r3) = (&reports[0], &reports[1]);
    eprintln!(
        "node 2: {} iterations, {} bad samples; node 3: {} iterations, {} bad samples",
        r2.iterations, r2.bad_samples, r3.iterations, r3.bad_samples
    );
    assert_eq!(
        r2.iterations, FED,
        "node 2 takes every sample of its sensor"
    );
    assert_eq!(r2.bad_samples, 0);
    assert_eq!(
        r3.iterations, THIRD,
        "node 3 takes its own sensor's samples and none of sensor-2's"
    );
    assert_eq!(r3.bad_samples, 0);
    {
        let h = heard.lock().unwrap_or_else(|e| e.into_inner());
        assert_eq!(h.per_key.get(&samples2).copied(), Some(FED as usize));
        assert_eq!(h.per_key.get(&samples3).copied(), Some(THIRD as usize));
        assert!(h.marked.is_empty(), "a denied put arrived: {:?}", h.marked);
        assert_eq!(h.per_key.get(&keys.config()), None);
    }
    assert_eq!(*snooped.lock().unwrap_or_else(|e| e.into_inner()), 0);
    for s in [sensor, sensor3, observer, router] {
        let _ = tokio::time::timeout(Duration::from_secs(3), s.close()).await;
    }
    let _ = std::fs::remove_dir_all(&certs);
}
