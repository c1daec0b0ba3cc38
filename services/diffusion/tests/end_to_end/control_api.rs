//! The control API over real HTTP, as a user meets it: `diffusion run --api ADDR` (the paper
//! network in-process) and `diffusion control --config FILE` beside three `diffusion node`
//! processes. A PATCH switches the scheme on the live nodes, answers 200 once every node
//! acknowledged, and `GET /v1/nodes/{k}` shows each node running the new version; SIGTERM
//! stops everything with exit 0.

use std::process::Stdio;

use crate::common::{Children, SCENARIO, bin, dir, free_port, stop};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

fn agent() -> ureq::Agent {
    ureq::Agent::config_builder()
        .http_status_as_error(false)
        .timeout_global(Some(Duration::from_secs(30)))
        .build()
        .into()
}

/// `(status, JSON body)` of one request (`body` sent as JSON).
fn call(method: &str, url: &str, body: Option<Value>) -> (u16, Value) {
    let a = agent();
    let response = match (method, body) {
        ("GET", _) => a.get(url).call(),
        ("PATCH", Some(b)) => a
            .patch(url)
            .header("content-type", "application/json")
            .send(b.to_string()),
        other => panic!("unsupported {other:?}"),
    };
    let mut response = response.unwrap_or_else(|e| panic!("{method} {url}: {e}"));
    let status = response.status().as_u16();
    let text = response.body_mut().read_to_string().unwrap();
    (status, serde_json::from_str(&text).unwrap_or(Value::Null))
}

/// Polls `GET url` until `ok` holds on its body (200), or panics after `within`.
fn wait_for(url: &str, within: Duration, ok: impl Fn(&Value) -> bool) -> Value {
    let deadline = Instant::now() + within;
    loop {
        if let Ok(mut r) = agent().get(url).call()
            && r.status().as_u16() == 200
            && let Ok(text) = r.body_mut().read_to_string()
            && let Ok(v) = serde_json::from_str::<Value>(&text)
            && ok(&v)
        {
            return v;
        }
        assert!(Instant::now() < deadline, "{url}: condition not met");
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Every node's `live.config_version` from `GET /v1/nodes/{k}`.
fn running_versions(base: &str, n: usize) -> Vec<u64> {
    (1..=n)
        .map(|k| {
            let (status, v) = call("GET", &format!("{base}/v1/nodes/{k}"), None);
            assert_eq!(status, 200, "{v}");
            v["live"]["config_version"].as_u64().unwrap_or(u64::MAX)
        })
        .collect()
}

#[test]
fn run_serves_the_control_api() {
    let _serial = crate::common::one_network_at_a_time();
    let api = free_port();
    let base = format!("http://127.0.0.1:{api}");
    let child = bin()
        .args(["run", "--scheme", "full", "--rate-hz", "500"])
        .args(["--zenoh-listen", &format!("tcp/127.0.0.1:{}", free_port())])
        .args(["--api", &format!("127.0.0.1:{api}"), "--no-dashboard"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut children = Children(vec![child]);
    // every node heard of, with telemetry
    wait_for(&format!("{base}/healthz"), Duration::from_secs(60), |v| {
        v["nodes_alive"] == 7
    });
    let before = wait_for(
        &format!("{base}/v1/network"),
        Duration::from_secs(10),
        |v| v["version"] == 0,
    );
    assert_eq!(before["scheme"]["name"], "full");
    assert_eq!(before["payload_bits_per_node_iteration"], 384);

    let (status, body) = call(
        "PATCH",
        &format!("{base}/v1/network"),
        Some(json!({"scheme": {"name": "single-bit-sign"}})),
    );
    assert_eq!(status, 200, "{body}");
    assert_eq!(body["version"], 1);
    assert_eq!(body["outcome"]["applied"], json!([1, 2, 3, 4, 5, 6, 7]));
    assert_eq!(running_versions(&base, 7), vec![1; 7]);
    // a refused change: 422, the version stays
    let (status, body) = call(
        "PATCH",
        &format!("{base}/v1/network"),
        Some(json!({"mu": 50.0})),
    );
    assert_eq!(status, 422, "{body}");
    assert_eq!(body["error"]["code"], "mean_unstable");
    assert_eq!(
        call("GET", &format!("{base}/v1/network"), None).1["version"],
        1
    );

    let child = children.0.remove(0);
    let (ok, out, err) = stop(child, Duration::from_secs(30));
    assert!(ok, "SIGTERM: {err}");
    assert!(
        err.contains(&format!("control API on http://127.0.0.1:{api}")),
        "{err}"
    );
    assert!(
        out.contains("single-bit-sign (configuration version 1, started as full): network MSD"),
        "the summary names the scheme the network ended on: {out}"
    );
    assert!(!err.contains("panicked"), "{err}");
    // the port is free again: the API stopped with the run
    std::net::TcpListener::bind(("127.0.0.1", api)).expect("the API's port is released");
}

#[test]
fn the_control_process_reconfigures_node_processes() {
    let _serial = crate::common::one_network_at_a_time();
    let d = dir("api", "control");
    std::fs::write(d.join("triangle.toml"), SCENARIO).unwrap();
    let (api, control_port) = (free_port(), free_port());
    std::fs::write(
        d.join("network.toml"),
        format!(
            r#"
network = "procs-control"
scenario = "triangle.toml"
[node]
rate_hz = 300.0
[control]
listen = "127.0.0.1:{api}"
apply_timeout_secs = 10.0
"#
        ),
    )
    .unwrap();
    let base = format!("http://127.0.0.1:{api}");
    let mut children = Children(Vec::new());
    let control = bin()
        .arg("control")
        .arg("--config")
        .arg(d.join("network.toml"))
        .args(["--listen", &format!("tcp/127.0.0.1:{control_port}")])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    children.0.push(control);
    wait_for(&format!("{base}/healthz"), Duration::from_secs(30), |_| {
        true
    });
    // every node connects to the control service and to the nodes before it
    let ports: Vec<u16> = (0..3).map(|_| free_port()).collect();
    for k in 0..3 {
        let mut cmd = bin();
        cmd.arg("node")
            .arg("--config")
            .arg(d.join("network.toml"))
            .args(["--id", &(k + 1).to_string()])
            .args(["--listen", &format!("tcp/127.0.0.1:{}", ports[k])])
            .args(["--connect", &format!("tcp/127.0.0.1:{control_port}")]);
        for p in &ports[..k] {
            cmd.args(["--connect", &format!("tcp/127.0.0.1:{p}")]);
        }
        cmd.stdout(Stdio::piped()).stderr(Stdio::piped());
        children.0.push(cmd.spawn().unwrap());
    }
    wait_for(&format!("{base}/healthz"), Duration::from_secs(60), |v| {
        v["nodes_alive"] == 3
    });
    // the network file names no resilience: a deployment runs the default from version 0
    let (_, v0) = call("GET", &format!("{base}/v1/network"), None);
    assert_eq!(v0["version"], 0, "{v0}");
    assert_eq!(
        v0["resilience"],
        json!({"exclude": 1, "window": 100}),
        "{v0}"
    );
    let (status, body) = call(
        "PATCH",
        &format!("{base}/v1/network"),
        Some(json!({"scheme": {"name": "reduced-dim", "r": 2}, "mu": 0.2})),
    );
    assert_eq!(status, 200, "{body}");
    assert_eq!(body["network"]["resilience"]["exclude"], 1, "{body}");
    assert_eq!(body["version"], 1);
    assert_eq!(body["outcome"]["applied"], json!([1, 2, 3]));
    assert_eq!(running_versions(&base, 3), vec![1; 3]);
    let v = call("GET", &format!("{base}/v1/nodes/2"), None).1;
    assert_eq!(v["scheme"], json!({"name": "reduced-dim", "r": 2}), "{v}");
    assert_eq!(v["mu"], 0.2);

    // the nodes first (each prints its report), then the control service
    let mut reports = Vec::new();
    for child in children.0.drain(1..).collect::<Vec<_>>() {
        let (ok, out, err) = stop(child, Duration::from_secs(30));
        assert!(ok, "node: {err}");
        assert!(!err.contains("panicked"), "{err}");
        let line = out.lines().last().expect("a report line").to_string();
        reports.push(serde_json::from_str::<Value>(&line).unwrap());
    }
    for r in &reports {
        assert_eq!(r["config_version"], 1, "{r}");
        assert_eq!(r["bad_configs"], 0, "{r}");
    }
    let control = children.0.remove(0);
    let (ok, _, err) = stop(control, Duration::from_secs(30));
    assert!(ok, "control: {err}");
    assert!(err.contains("API on http://127.0.0.1"), "{err}");
}
