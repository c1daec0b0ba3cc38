//! The control API on a live network (issue 4): the 7-node paper network free-running over
//! zenoh, the control service on the harness's observer session, requests through the whole
//! axum router.
//!
//! - `full` → `single-bit-sign` while it runs: the PATCH answers 200 once all seven nodes
//!   acknowledged; from then on every node sends exactly 1 payload bit per iteration (384
//!   before: m = 6 doubles), and the MSD stays bounded and keeps converging.
//! - `mu` and the weights (a rule, then one node's `mu`): every node acknowledges each
//!   version, and `GET /v1/nodes/{k}` shows the new values and the version the node runs.
//! - A node that hangs during a PATCH (frozen by fault injection: its liveliness token
//!   stays, it takes nothing in): 504 naming it, the six others applied the version; thawed,
//!   it catches up; killed and restarted, it starts on the current version (late joiner).
//! - The control service stopped mid-run and started again on the same session (issue 14),
//!   once with its state file and once without it (a lost volume): `GET /v1/network` and the
//!   configuration part of every `GET /v1/nodes/{k}` are what they were before; a `PATCH` of
//!   `mu` alone keeps the scheme the network runs (not the network file's `full`); a node
//!   killed and restarted afterwards runs the current version; and every PATCH answered 200
//!   is run by every live node (their own telemetry says so), never only promised.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use diffusion_control::StateFile;
use diffusion_estimator::Scenario;
use diffusion_harness::{
    ApiOptions, Harness, HarnessConfig, Method, StatusCode, db, one_at_a_time, scheme_index,
};
use diffusion_node::Mode;
use serde_json::{Value, json};

/// Nodes iterate at 1000 Hz: a few thousand iterations per test on two cores.
const RATE_HZ: f64 = 1000.0;

/// Waits on the network are generous: CI machines are slow and loaded.
const WAIT: Duration = Duration::from_secs(60);

async fn start(network: &str, options: ApiOptions) -> Harness {
    let scenario = Arc::new(Scenario::paper_fig3());
    let full = scheme_index(&scenario, "full").expect("paper-fig3 has full");
    let mut config = HarnessConfig::new(network, scenario, full, 7);
    config.mode = Mode::FreeRunning {
        rate_hz: Some(RATE_HZ),
    };
    config.control = Some(options);
    Harness::start(config).await.expect("harness starts")
}

fn all(h: &Harness) -> Vec<usize> {
    (0..h.nodes()).collect()
}

/// Per node: `(seq, payload_bits_sent)` of its latest telemetry.
fn bits(h: &Harness) -> Vec<(u64, u64)> {
    h.latest()
        .into_iter()
        .map(|t| t.map_or((0, 0), |t| (t.seq, t.payload_bits_sent)))
        .collect()
}

/// Per node: payload bits per iteration between two `bits` readings.
fn bits_per_iteration(before: &[(u64, u64)], after: &[(u64, u64)]) -> Vec<f64> {
    before
        .iter()
        .zip(after)
        .map(|(b, a)| (a.1 - b.1) as f64 / (a.0 - b.0) as f64)
        .collect()
}

/// Waits until every running node's telemetry passed iteration `seq`.
async fn wait_past(h: &Harness, seq: u64) {
    h.wait_until(
        |h| (0..h.nodes()).all(|k| !h.is_running(k) || h.iteration(k) > seq),
        WAIT,
    )
    .await
    .unwrap_or_else(|_| panic!("every node passes iteration {seq}"));
}

fn min_iteration(h: &Harness) -> u64 {
    (0..h.nodes()).map(|k| h.iteration(k)).min().unwrap_or(0)
}

fn max_iteration(h: &Harness) -> u64 {
    (0..h.nodes()).map(|k| h.iteration(k)).max().unwrap_or(0)
}

/// The version every node's telemetry names.
fn versions(h: &Harness) -> Vec<u64> {
    h.latest()
        .into_iter()
        .map(|t| t.map_or(u64::MAX, |t| t.config_version))
        .collect()
}

async fn patch(h: &Harness, path: &str, body: Value) -> diffusion_harness::ApiResponse {
    h.api(Method::PATCH, path, Some(body), &[])
        .await
        .expect("the router answers")
}

async fn get(h: &Harness, path: &str) -> Value {
    let r = h
        .api(Method::GET, path, None, &[])
        .await
        .expect("the router answers");
    assert_eq!(r.status, StatusCode::OK, "GET {path}: {}", r.text);
    r.body
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn full_to_single_bit_sign_on_a_live_network() {
    let _serial = one_at_a_time().await;
    let h = start("control-scheme", ApiOptions::default()).await;
    let nodes = all(&h);
    // converge under full first
    h.wait_until(|h| h.network_msd_db().is_some_and(|d| d < -12.0), WAIT)
        .await
        .expect("full converges");
    let t0 = max_iteration(&h);
    let before_a = bits(&h);
    wait_past(&h, t0 + 200).await;
    let before_b = bits(&h);
    let full_bits = bits_per_iteration(&before_a, &before_b);
    assert!(
        full_bits.iter().all(|&b| b == 384.0),
        "full sends m = 6 doubles: {full_bits:?}"
    );
    let t1 = max_iteration(&h);
    wait_past(&h, t1 + 300).await;
    let t2 = min_iteration(&h);
    let msd_before = h.mean_msd(&nodes, t2 - 300..=t2).expect("telemetry");

    let r = patch(
        &h,
        "/v1/network",
        json!({"scheme": {"name": "single-bit-sign"}}),
    )
    .await;
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    assert_eq!(r.body["version"], 1);
    assert_eq!(r.body["outcome"]["applied"], json!([1, 2, 3, 4, 5, 6, 7]));
    assert_eq!(r.body["network"]["scheme"]["name"], "single-bit-sign");
    assert_eq!(r.body["network"]["payload_bits_per_node_iteration"], 1);
    assert_eq!(r.etag.as_deref(), Some("\"1\""));
    // every node runs it: the acks said so, and their telemetry says so
    let switched = max_iteration(&h);
    wait_past(&h, switched + 1).await;
    assert_eq!(versions(&h), vec![1; 7]);

    let after_a = bits(&h);
    wait_past(&h, switched + 1000).await;
    let after_b = bits(&h);
    let sign_bits = bits_per_iteration(&after_a, &after_b);
    assert!(
        sign_bits.iter().all(|&b| b == 1.0),
        "single-bit-sign sends 1 bit per node-iteration: {sign_bits:?}"
    );
    // the MSD stays bounded through the switch and keeps converging
    wait_past(&h, switched + 3000).await;
    let windows: Vec<f64> = (0..6)
        .map(|w| {
            let from = switched + 1 + 500 * w;
            db(h.mean_msd(&nodes, from..=from + 499).expect("telemetry"))
        })
        .collect();
    let before_db = db(msd_before);
    eprintln!("MSD before the switch {before_db:.2} dB; after, per 500 iterations: {windows:.2?}");
    assert!(
        windows
            .iter()
            .all(|w| w.is_finite() && *w < before_db + 3.0),
        "bounded: {before_db:.2} dB before, {windows:.2?} after"
    );
    assert!(
        windows[5] < -12.0,
        "still converged 3000 iterations after: {windows:.2?}"
    );
    let reports = h.stop().await.expect("clean stop");
    assert!(reports.iter().all(|r| r.config_version == 1));
    assert!(reports.iter().all(|r| r.bad_configs == 0));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn mu_and_weights_reach_every_node() {
    let _serial = one_at_a_time().await;
    let h = start("control-mu", ApiOptions::default()).await;
    wait_past(&h, 100).await;
    let scenario = Scenario::paper_fig3();

    // network-wide mu and a new rule, against the version we read
    let network = h
        .api(Method::GET, "/v1/network", None, &[])
        .await
        .expect("answers");
    assert_eq!(network.etag.as_deref(), Some("\"0\""));
    let r = h
        .api(
            Method::PATCH,
            "/v1/network",
            Some(json!({"mu": 0.02, "combination": {"rule": "uniform"}})),
            &[("if-match", "\"0\"")],
        )
        .await
        .expect("answers");
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    assert_eq!(r.body["version"], 1);
    assert_eq!(r.body["outcome"]["pending"], json!([]));
    wait_past(&h, max_iteration(&h) + 1).await;
    assert_eq!(versions(&h), vec![1; 7]);
    for k in 1..=7 {
        let v = get(&h, &format!("/v1/nodes/{k}")).await;
        assert_eq!(v["version"], 1);
        assert_eq!(v["mu"], 0.02, "node {k}: {v}");
        let degree = scenario.topology.closed_degree(k - 1) as f64;
        let uniform = 1.0 / degree;
        assert!(
            (v["self_weight"].as_f64().unwrap() - uniform).abs() < 1e-12,
            "{v}"
        );
        for n in v["neighbours"].as_array().expect("neighbours") {
            assert!(
                (n["weight"].as_f64().unwrap() - uniform).abs() < 1e-12,
                "{v}"
            );
        }
        assert_eq!(
            v["live"]["config_version"], 1,
            "node {k} runs version 1: {v}"
        );
        assert_eq!(v["live"]["alive"], true);
    }
    // a stale If-Match is refused and changes nothing
    let stale = h
        .api(
            Method::PATCH,
            "/v1/network",
            Some(json!({"mu": 0.03})),
            &[("if-match", "\"0\"")],
        )
        .await
        .expect("answers");
    assert_eq!(stale.status, StatusCode::CONFLICT, "{}", stale.text);
    assert_eq!(get(&h, "/v1/network").await["version"], 1);

    // one node's mu
    let r = patch(&h, "/v1/nodes/3", json!({"mu": 0.01})).await;
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    assert_eq!(r.body["version"], 2);
    wait_past(&h, max_iteration(&h) + 1).await;
    assert_eq!(versions(&h), vec![2; 7]);
    for k in 1..=7 {
        let v = get(&h, &format!("/v1/nodes/{k}")).await;
        let mu = if k == 3 { 0.01 } else { 0.02 };
        assert_eq!(v["mu"], mu, "node {k}: {v}");
        assert_eq!(v["live"]["config_version"], 2, "node {k}: {v}");
    }
    // and the network keeps learning under the new settings
    let now = max_iteration(&h);
    wait_past(&h, now + 2000).await;
    let m = db(h
        .mean_msd(&all(&h), now + 1500..=now + 2000)
        .expect("telemetry"));
    assert!(m < -10.0, "converged under version 2: {m:.2} dB");
    let metrics = h
        .api(Method::GET, "/metrics", None, &[])
        .await
        .expect("answers");
    assert!(metrics.text.contains("config_version"), "{}", metrics.text);
    let reports = h.stop().await.expect("clean stop");
    assert!(reports.iter().all(|r| r.config_version == 2));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_node_stopped_during_a_patch_is_named_and_catches_up() {
    let _serial = one_at_a_time().await;
    let options = ApiOptions {
        apply_timeout: Duration::from_millis(1500),
        ..ApiOptions::default()
    };
    let mut h = start("control-laggard", options).await;
    wait_past(&h, 100).await;
    h.faults().freeze(3); // node 4 hangs: token stays, nothing taken in
    tokio::time::sleep(Duration::from_millis(100)).await;
    let r = patch(
        &h,
        "/v1/network",
        json!({"scheme": {"name": "reduced-dim", "r": 2}}),
    )
    .await;
    assert_eq!(r.status, StatusCode::GATEWAY_TIMEOUT, "{}", r.text);
    let e = &r.body["error"];
    assert_eq!(e["code"], "apply_timeout");
    assert_eq!(e["pending"], json!([4]));
    assert_eq!(e["applied"], json!([1, 2, 3, 5, 6, 7]));
    assert!(
        e["message"].as_str().unwrap_or("").contains("node(s) 4"),
        "{e}"
    );
    // the version was accepted: current, run by the six others
    assert_eq!(get(&h, "/v1/network").await["version"], 1);
    let acked: Vec<Option<u64>> = (1..=7)
        .map(|k| h.control_nodes().expect("control").acked(k))
        .collect();
    assert_eq!(acked[3], Some(0), "node 4 runs version 0 still: {acked:?}");
    assert!(
        acked
            .iter()
            .enumerate()
            .all(|(i, a)| i == 3 || *a == Some(1))
    );
    let others_seq = max_iteration(&h);
    for (k, v) in versions(&h).into_iter().enumerate() {
        if k != 3 {
            assert_eq!(v, 1, "node {} runs version 1", k + 1);
        }
    }

    // thawed, it takes the queued configuration and switches
    h.faults().thaw(3);
    h.wait_until(
        |h| h.telemetry(3).is_some_and(|t| t.config_version == 1),
        WAIT,
    )
    .await
    .expect("node 4 catches up");
    assert_eq!(h.control_nodes().expect("control").acked(4), Some(1));
    let v = get(&h, "/v1/nodes/4").await;
    assert_eq!(v["live"]["config_version"], 1, "{v}");

    // killed and restarted, it starts on the current version (fetched at start)
    h.kill(3).await.expect("kill node 4");
    let r = patch(&h, "/v1/network", json!({"mu": 0.04})).await;
    assert_eq!(
        r.status,
        StatusCode::OK,
        "a down node is not waited for: {}",
        r.text
    );
    assert_eq!(r.body["outcome"]["not_live"], json!([4]));
    h.restart(3).await.expect("restart node 4");
    // it asks for the current version at start; if its links were not up yet, the control
    // service's reconciliation sends it (its telemetry names an older version)
    h.wait_until(
        |h| h.telemetry(3).is_some_and(|t| t.config_version == 2),
        WAIT,
    )
    .await
    .expect("the late joiner runs the current version");
    let t = h.telemetry(3).expect("telemetry");
    eprintln!("restarted node 4 runs version 2 at its iteration {}", t.seq);
    // the rest kept going the whole time
    assert!(
        [0, 1, 2, 4, 5, 6]
            .iter()
            .all(|&k| h.iteration(k) > others_seq),
        "the others kept iterating"
    );
    let now = max_iteration(&h);
    wait_past(&h, now + 1500).await;
    let m = db(h
        .mean_msd(&[0, 1, 2, 4, 5, 6], now + 1000..=now + 1500)
        .expect("telemetry"));
    assert!(m < -10.0, "the others converge under version 2: {m:.2} dB");
    let reports = h.stop().await.expect("clean stop");
    assert!(reports.iter().all(|r| r.config_version == 2), "{reports:?}");
}

fn state_dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("diffusion-control-restart-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

fn options(state: Option<&PathBuf>) -> ApiOptions {
    ApiOptions {
        state_file: state.map(|p| StateFile::new(p, "control-restart")),
        ..ApiOptions::default()
    }
}

/// `GET /v1/network` and the configuration part of every `GET /v1/nodes/{k}` (the `live`
/// part is the nodes' own and moves on).
async fn views(h: &Harness) -> Vec<Value> {
    let mut out = vec![get(h, "/v1/network").await];
    for k in 1..=h.nodes() {
        let mut node = get(h, &format!("/v1/nodes/{k}")).await;
        if let Some(o) = node.as_object_mut() {
            o.remove("live");
        }
        out.push(node);
    }
    out
}

/// A PATCH that must be answered 200 at `version`, and then be what every running node's own
/// telemetry says it runs (an "applied" that is not true fails here).
async fn patch_applied(h: &Harness, body: Value, version: u64) -> Value {
    let r = patch(h, "/v1/network", body.clone()).await;
    assert_eq!(r.status, StatusCode::OK, "PATCH {body}: {}", r.text);
    assert_eq!(r.body["version"], version, "{}", r.text);
    let running: Vec<u64> = (1..=h.nodes() as u64)
        .filter(|k| h.is_running(*k as usize - 1))
        .collect();
    assert_eq!(r.body["outcome"]["applied"], json!(running), "{}", r.text);
    // the acknowledgement comes from the node when it switched: its next telemetry names it
    wait_past(h, max_iteration(h) + 1).await;
    for k in 0..h.nodes() {
        if h.is_running(k) {
            let t = h.telemetry(k).expect("telemetry");
            assert_eq!(
                t.config_version,
                version,
                "node {} was reported applied: {}",
                k + 1,
                r.text
            );
        }
    }
    r.body
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restarted_control_service_shows_and_builds_on_what_runs() {
    let _serial = one_at_a_time().await;
    let dir = state_dir();
    let file = dir.join("control.json");
    let mut h = start("control-restart", options(Some(&file))).await;
    wait_past(&h, 100).await;

    // the network moves away from its file's version 0: another scheme, then mu
    patch_applied(&h, json!({"scheme": {"name": "reduced-dim", "r": 2}}), 1).await;
    patch_applied(&h, json!({"mu": 0.02}), 2).await;
    let before = views(&h).await;
    assert_eq!(before[0]["scheme"]["name"], "reduced-dim");

    // 1. stopped and started on its state file
    h.stop_control().expect("control runs");
    let seq = max_iteration(&h);
    wait_past(&h, seq + 200).await; // the nodes go on without it
    h.start_control(options(Some(&file)))
        .await
        .expect("control starts on its file");
    assert_eq!(
        views(&h).await,
        before,
        "the same after a restart on its file"
    );
    let after = patch_applied(&h, json!({"mu": 0.025}), 3).await;
    assert_eq!(
        after["network"]["scheme"],
        json!({"name": "reduced-dim", "r": 2})
    );
    assert_eq!(after["network"]["mu"], json!(vec![0.025; 7]));
    let before = views(&h).await;

    // 2. stopped, its volume lost: started without a file, it adopts what the nodes run
    h.stop_control().expect("control runs");
    std::fs::remove_file(&file).expect("the state file existed");
    let lost = dir.join("lost.json");
    h.start_control(options(Some(&lost)))
        .await
        .expect("control starts without a file");
    assert_eq!(
        views(&h).await,
        before,
        "the same after a restart that adopted the running version"
    );
    assert!(lost.exists(), "the adopted version is kept at once");
    let after = patch_applied(&h, json!({"mu": 0.03}), 4).await;
    assert_eq!(
        after["network"]["scheme"],
        json!({"name": "reduced-dim", "r": 2})
    );

    // 3. a node restarted afterwards runs the current version
    h.kill(4).await.expect("kill node 5");
    h.restart(4).await.expect("restart node 5");
    h.wait_until(
        |h| h.telemetry(4).is_some_and(|t| t.config_version == 4),
        WAIT,
    )
    .await
    .expect("the restarted node runs version 4");
    let v = get(&h, "/v1/nodes/5").await;
    assert_eq!(v["version"], 4, "{v}");
    assert_eq!(v["mu"], 0.03, "{v}");

    // and the network kept learning across it all
    let now = max_iteration(&h);
    wait_past(&h, now + 1500).await;
    let m = db(h
        .mean_msd(&[0, 1, 2, 3, 5, 6], now + 1000..=now + 1500)
        .expect("telemetry"));
    eprintln!("network MSD after two control restarts: {m:.2} dB");
    assert!(m < -10.0, "converged: {m:.2} dB");
    let reports = h.stop().await.expect("clean stop");
    assert!(reports.iter().all(|r| r.config_version == 4), "{reports:?}");
    assert!(reports.iter().all(|r| r.bad_configs == 0), "{reports:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
