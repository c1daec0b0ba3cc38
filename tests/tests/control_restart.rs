//! The control service restarted under a running network (issue 14): the 7-node paper network
//! free-running over zenoh, the control service stopped mid-run and started again on the
//! same session, once with its state file and once without it (a lost volume).
//!
//! After each restart `GET /v1/network` and the configuration part of every
//! `GET /v1/nodes/{k}` are what they were before; a `PATCH` of `mu` alone keeps the scheme the
//! network runs (not the network file's `full`); a node killed and restarted afterwards runs
//! the current version; and every PATCH answered 200 is run by every live node (their own
//! telemetry says so), never only promised.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use diffusion_control::StateFile;
use diffusion_estimator::Scenario;
use diffusion_harness::{ApiOptions, Harness, HarnessConfig, Method, StatusCode, one_at_a_time};
use diffusion_node::Mode;
use serde_json::{Value, json};

const WAIT: Duration = Duration::from_secs(60);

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

async fn get(h: &Harness, path: &str) -> Value {
    let r = h
        .api(Method::GET, path, None, &[])
        .await
        .expect("the router answers");
    assert_eq!(r.status, StatusCode::OK, "GET {path}: {}", r.text);
    r.body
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

fn max_iteration(h: &Harness) -> u64 {
    (0..h.nodes()).map(|k| h.iteration(k)).max().unwrap_or(0)
}

/// Waits until every running node has iterated past `seq`.
async fn wait_past(h: &Harness, seq: u64) {
    h.wait_until(
        |h| (0..h.nodes()).all(|k| !h.is_running(k) || h.iteration(k) > seq),
        WAIT,
    )
    .await
    .unwrap_or_else(|_| panic!("every node passes iteration {seq}"));
}

/// A PATCH that must be answered 200 at `version`, and then be what every running node's own
/// telemetry says it runs (an "applied" that is not true fails here).
async fn patch_applied(h: &Harness, body: Value, version: u64) -> Value {
    let r = h
        .api(Method::PATCH, "/v1/network", Some(body.clone()), &[])
        .await
        .expect("the router answers");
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
    let scenario = Arc::new(Scenario::paper_fig3());
    let full = diffusion_harness::scheme_index(&scenario, "full").expect("full");
    let mut config = HarnessConfig::new("control-restart", scenario, full, 7);
    config.mode = Mode::FreeRunning {
        rate_hz: Some(1000.0),
    };
    config.control = Some(options(Some(&file)));
    let mut h = Harness::start(config).await.expect("harness starts");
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
    let m = diffusion_harness::db(
        h.mean_msd(&[0, 1, 2, 3, 5, 6], now + 1000..=now + 1500)
            .expect("telemetry"),
    );
    eprintln!("network MSD after two control restarts: {m:.2} dB");
    assert!(m < -10.0, "converged: {m:.2} dB");
    let reports = h.stop().await.expect("clean stop");
    assert!(reports.iter().all(|r| r.config_version == 4), "{reports:?}");
    assert!(reports.iter().all(|r| r.bad_configs == 0), "{reports:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
