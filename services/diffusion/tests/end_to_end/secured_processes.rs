//! A secured deployment as separate processes, the way an operator starts one:
//! `diffusion certs` fills a directory, `diffusion router --config` listens on TLS with the
//! ACL, `diffusion control` and three `diffusion node`s are its clients with their own
//! certificates; the API speaks HTTPS with the deployment's CA (`diffusion probe --ca`, and a
//! PATCH applied by every node). A service given the wrong files fails at once with one line
//! (exit 2): another identity's certificate, a missing key, a plaintext endpoint.

use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

use crate::common::{Children, SCENARIO, assert_usage_error, bin, dir, free_port, stop};
use serde_json::{Value, json};

fn agent(ca: &Path) -> ureq::Agent {
    // the process-wide provider, as `diffusion` itself installs it
    #[allow(deprecated)]
    let _ = rustls::crypto::ring::default_provider().install_default();
    let pem = std::fs::read(ca).unwrap();
    let cert = ureq::tls::Certificate::from_pem(&pem).unwrap();
    let tls = ureq::tls::TlsConfig::builder()
        .provider(ureq::tls::TlsProvider::Rustls)
        .root_certs(ureq::tls::RootCerts::new_with_certs(&[cert]))
        .build();
    ureq::Agent::config_builder()
        .http_status_as_error(false)
        .timeout_global(Some(Duration::from_secs(20)))
        .tls_config(tls)
        .build()
        .into()
}

fn call(
    agent: &ureq::Agent,
    method: &str,
    url: &str,
    token: &str,
    body: Option<Value>,
) -> (u16, Value) {
    let response = match (method, body) {
        ("PATCH", Some(b)) => agent
            .patch(url)
            .header("authorization", &format!("Bearer {token}"))
            .header("content-type", "application/json")
            .send(b.to_string()),
        _ => agent.get(url).call(),
    };
    match response {
        Ok(mut r) => {
            let status = r.status().as_u16();
            let text = r.body_mut().read_to_string().unwrap_or_default();
            (status, serde_json::from_str(&text).unwrap_or(Value::Null))
        }
        Err(e) => (0, json!({ "transport": e.to_string() })),
    }
}

fn network_file(d: &Path, name: &str, router: u16, api: u16, certs: &Path) {
    std::fs::write(
        d.join(name),
        format!(
            r#"
network = "secured-procs"
scenario = "triangle.toml"
[node]
rate_hz = 300.0
[security]
certs = "{}"
[zenoh]
connect = ["tls/127.0.0.1:{router}"]
[control]
listen = "127.0.0.1:{api}"
token_env = "SECURED_TEST_TOKEN"
apply_timeout_secs = 10.0
"#,
            certs.display()
        ),
    )
    .unwrap();
}

#[test]
fn a_secured_deployment_of_processes() {
    let _serial = crate::common::one_network_at_a_time();
    let d = dir("secured", "procs");
    std::fs::write(d.join("triangle.toml"), SCENARIO).unwrap();
    let (router, api) = (free_port(), free_port());
    let certs = d.join("certs");
    network_file(&d, "network.toml", router, api, &certs);
    let net = d.join("network.toml");
    let o = bin()
        .args(["certs", "--config"])
        .arg(&net)
        .arg("--out")
        .arg(&certs)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let token = std::fs::read_to_string(certs.join("token")).unwrap();
    // again: refused (it would replace the CA), unless --if-empty
    let o = bin()
        .args(["certs", "--config"])
        .arg(&net)
        .arg("--out")
        .arg(&certs)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let o = bin()
        .args(["certs", "--if-empty", "--config"])
        .arg(&net)
        .arg("--out")
        .arg(&certs)
        .output()
        .unwrap();
    assert!(o.status.success());

    // wrong files: one line, exit 2, before any network
    let flat = d.join("node-1-only");
    std::fs::create_dir_all(&flat).unwrap();
    for f in ["ca.pem", "cert.pem", "key.pem"] {
        std::fs::copy(certs.join("node-1").join(f), flat.join(f)).unwrap();
    }
    network_file(&d, "impostor.toml", router, api, &flat);
    let nokey = d.join("no-key");
    std::fs::create_dir_all(&nokey).unwrap();
    for f in ["ca.pem", "cert.pem"] {
        std::fs::copy(certs.join("node-2").join(f), nokey.join(f)).unwrap();
    }
    network_file(&d, "nokey.toml", router, api, &nokey);
    std::fs::write(
        d.join("plain.toml"),
        std::fs::read_to_string(&net)
            .unwrap()
            .replace("tls/127.0.0.1", "tcp/127.0.0.1"),
    )
    .unwrap();
    for (file, id, says) in [
        ("impostor.toml", "2", "node-1"),
        ("nokey.toml", "2", "key.pem"),
        ("plain.toml", "1", "tls/"),
    ] {
        let started = Instant::now();
        let o = bin()
            .args(["node", "--config"])
            .arg(d.join(file))
            .args(["--id", id])
            .output()
            .unwrap();
        assert_usage_error(&o, says, &file);
        assert!(started.elapsed() < Duration::from_secs(10), "{file}");
    }

    let mut children = Children(Vec::new());
    let spawn = |args: &[&str]| {
        bin()
            .args(args)
            .arg("--config")
            .arg(&net)
            .env("SECURED_TEST_TOKEN", &token)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    children.0.push(spawn(&[
        "router",
        "--listen",
        &format!("tls/127.0.0.1:{router}"),
    ]));
    std::thread::sleep(Duration::from_millis(500));
    children.0.push(spawn(&["control"]));
    for k in 1..=3 {
        children.0.push(spawn(&["node", "--id", &k.to_string()]));
    }
    let base = format!("https://127.0.0.1:{api}");
    let agent = agent(&certs.join("ca.pem"));
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let (status, v) = call(&agent, "GET", &format!("{base}/healthz"), "", None);
        if status == 200 && v["nodes_alive"] == 3 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the secured network did not come up: {v}"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    let probe = bin()
        .args(["probe", &format!("{base}/healthz"), "--ca"])
        .arg(certs.join("ca.pem"))
        .output()
        .unwrap();
    assert!(
        probe.status.success(),
        "{}",
        String::from_utf8_lossy(&probe.stderr)
    );
    // without the deployment's CA the API's certificate is not trusted
    let probe = bin()
        .args(["probe", &format!("{base}/healthz")])
        .output()
        .unwrap();
    assert!(!probe.status.success());
    let (status, body) = call(
        &agent,
        "PATCH",
        &format!("{base}/v1/network"),
        &token,
        Some(json!({"scheme": {"name": "single-bit-sign"}})),
    );
    assert_eq!(status, 200, "{body}");
    assert_eq!(body["outcome"]["applied"], json!([1, 2, 3]), "{body}");
    let (status, _) = call(
        &agent,
        "PATCH",
        &format!("{base}/v1/network"),
        "wrong-token",
        Some(json!({"mu": 0.1})),
    );
    assert_eq!(status, 401);

    for child in children.0.drain(..).rev().collect::<Vec<_>>() {
        let (ok, _, err) = stop(child, Duration::from_secs(30));
        assert!(ok, "{err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    let _ = std::fs::remove_dir_all(&d);
}
