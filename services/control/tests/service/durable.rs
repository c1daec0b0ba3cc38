//! The control service's durable configuration, over the API with simulated nodes:
//!
//! - a service restarted on its state file shows exactly what it showed before
//!   (`GET /v1/network` and `/v1/nodes/{k}` equal, byte for byte), and a `PATCH` of `mu` alone
//!   builds on the running scheme, not on the network file's;
//! - the next version after a restart is above the stored one;
//! - a state file that cannot be written refuses the change (503 `state_unwritable`) and
//!   changes nothing, neither the version nor what the nodes were handed;
//! - a corrupt state file is a start error naming it, and it is left as it was.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use crate::common::{Call, FakeNodes, TOKEN};
use axum::Router;
use axum::http::StatusCode;
use diffusion_control::{ApiOptions, ControlState, StateFile, router};
use diffusion_estimator::Scenario;

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("diffusion-durable-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// A service of the paper network (`full`) keeping its state in `path`, over fresh fake
/// nodes: what a restart of `diffusion control` is.
fn start(path: &Path) -> Result<(Router, Arc<FakeNodes>), String> {
    let nodes = Arc::new(FakeNodes::new(7));
    let options = ApiOptions {
        token: Some(TOKEN.into()),
        apply_timeout: Duration::from_millis(150),
        request_timeout: Duration::from_secs(10),
        state_file: Some(StateFile::new(path, "paper")),
        ..ApiOptions::default()
    };
    let state = ControlState::from_scenario(
        Arc::new(Scenario::paper_fig3()),
        1,
        Arc::clone(&nodes) as Arc<dyn diffusion_control::Nodes>,
        options,
    )
    .map_err(|e| e.to_string())?;
    Ok((router(state), nodes))
}

async fn views(app: &Router) -> Vec<String> {
    let mut out = vec![Call::get("/v1/network").send(app).await.text];
    for k in 1..=7 {
        let node: serde_json::Value =
            serde_json::from_str(&Call::get(&format!("/v1/nodes/{k}")).send(app).await.text)
                .expect("JSON");
        // the live part is the nodes', not the configuration's
        let mut node = node;
        node.as_object_mut().map(|o| o.remove("live"));
        out.push(node.to_string());
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restart_comes_back_to_the_running_configuration() {
    let dir = temp("restart");
    let path = dir.join("control.json");
    let (app, _) = start(&path).expect("starts");
    assert!(path.exists(), "the initial version is written at start");
    let r = Call::patch(
        "/v1/network",
        r#"{"scheme": {"name": "reduced-dim", "r": 2}, "combination": {"rule": "uniform"}}"#,
    )
    .send(&app)
    .await;
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    let r = Call::patch("/v1/nodes/3", r#"{"mu": 0.05}"#)
        .send(&app)
        .await;
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    let before = views(&app).await;
    drop(app);

    let (app, nodes) = start(&path).expect("restarts on its state file");
    assert_eq!(views(&app).await, before, "GET differs after a restart");
    assert_eq!(crate::common::version(&app).await, 2);
    // a PATCH of mu alone keeps the running scheme and rule
    let r = Call::patch("/v1/network", r#"{"mu": 0.2}"#)
        .send(&app)
        .await;
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    let answer = r.json();
    assert_eq!(answer["version"], 3, "{answer}");
    let net = &answer["network"];
    assert_eq!(net["scheme"]["name"], "reduced-dim", "{net}");
    assert_eq!(net["scheme"]["r"], 2, "{net}");
    assert_eq!(net["combination"]["rule"], "uniform", "{net}");
    // the nodes were handed version 3 built on version 2
    let handed = nodes.distributed();
    assert_eq!(handed.last().map(|v| v.version), Some(3));
    let _ = std::fs::remove_dir_all(&dir);
}

#[cfg(unix)]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_unwritable_state_file_refuses_the_change_and_changes_nothing() {
    let dir = temp("unwritable");
    let path = dir.join("control.json");
    let (app, nodes) = start(&path).expect("starts");
    // a directory where the file should be renamed to: every write fails, even as root
    std::fs::remove_file(&path).expect("remove");
    std::fs::create_dir(&path).expect("a directory in the way");
    std::fs::write(path.join("keep"), b"x").expect("not empty");
    let r = Call::patch("/v1/network", r#"{"mu": 0.2}"#)
        .send(&app)
        .await;
    assert_eq!(r.status, StatusCode::SERVICE_UNAVAILABLE, "{}", r.text);
    let error = &r.json()["error"];
    assert_eq!(error["code"], "state_unwritable", "{error}");
    let message = error["message"].as_str().unwrap_or("");
    assert!(message.contains(&path.display().to_string()), "{message}");
    assert_eq!(crate::common::version(&app).await, 0, "the version moved");
    assert!(nodes.distributed().is_empty(), "a node was handed it");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_corrupt_state_file_is_a_start_error_naming_it() {
    let dir = temp("corrupt");
    let path = dir.join("control.json");
    std::fs::write(&path, b"{\"format\": 1, \"network\": \"paper\", \"nod").expect("write");
    let Err(e) = start(&path) else {
        panic!("a corrupt state file was accepted");
    };
    assert!(e.contains(&path.display().to_string()), "{e}");
    assert!(e.contains("not a control state file"), "{e}");
    assert_eq!(
        std::fs::read(&path).expect("read"),
        b"{\"format\": 1, \"network\": \"paper\", \"nod"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_revoked_set_survives_a_restart() {
    let dir = temp("revoked");
    let path = dir.join("control.json");
    let (app, _) = start(&path).expect("starts");
    let r = Call::patch("/v1/network", r#"{"revoked": ["node-3"]}"#)
        .send(&app)
        .await;
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    let before = views(&app).await;
    drop(app);
    let text = std::fs::read_to_string(&path).expect("state file");
    assert!(text.contains("\"revoked\""), "{text}");

    let (app, nodes) = start(&path).expect("restarts on its state file");
    assert_eq!(views(&app).await, before, "GET differs after a restart");
    let r = Call::patch("/v1/network", r#"{"mu": 0.2}"#)
        .send(&app)
        .await;
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    let handed = nodes.distributed();
    let last = handed.last().expect("version 2 went out");
    assert!(last.config.config().revoked.contains("node-3"));
    let _ = std::fs::remove_dir_all(&dir);
}
