//! Rotation with an offline CA, as an operator runs it: `diffusion certs init` makes the CA,
//! `issue` the router's and node 1's identities (node 1's for 10 days) into a directory that
//! holds no CA key, node 1 links to the router over mutual TLS, `renew` gives it a new key and
//! certificate (the router's is left: not due), and node 1 restarted on the renewed files
//! links again, with the new expiry. The quick-start form keeps working beside the
//! subcommands, and an identity the network does not have is refused in one line (exit 2).

use std::path::Path;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant, SystemTime};

use diffusion_security::{Identity, check_identity, tls_files};

use crate::common::{Children, SCENARIO, bin, dir, free_port, stop};

const DAY: Duration = Duration::from_secs(86_400);

fn run(args: &[&str], cwd: &Path) -> (i32, String, String) {
    let o = bin().args(args).current_dir(cwd).output().unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// `certs issue` of `who` from the CA in `ca/` into `ids/`, then `extra`.
fn issue<'a>(who: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec![
        "certs",
        "issue",
        "--config",
        "network.toml",
        "--identity",
        who,
        "--ca-key",
        "ca/ca.key",
        "--out",
        "ids",
    ];
    args.extend_from_slice(extra);
    args
}

/// `GET /healthz` of a node until 200 (it iterates with a router link), at most `within`.
fn healthy(port: u16, within: Duration) -> Result<(), String> {
    let agent: ureq::Agent = ureq::Agent::config_builder()
        .http_status_as_error(false)
        .timeout_global(Some(Duration::from_secs(2)))
        .build()
        .into();
    let deadline = Instant::now() + within;
    let mut last = String::new();
    while Instant::now() < deadline {
        match agent
            .get(&format!("http://127.0.0.1:{port}/healthz"))
            .call()
        {
            Ok(mut r) => {
                last = r.body_mut().read_to_string().unwrap_or_default();
                if r.status() == 200 {
                    return Ok(());
                }
            }
            Err(e) => last = e.to_string(),
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    Err(last)
}

/// Every file under `dir`, recursively.
fn files(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut all = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            all.extend(files(&path));
        } else {
            all.push(path);
        }
    }
    all
}

fn node(d: &Path, health: u16) -> Child {
    bin()
        .args(["node", "--config", "network.toml", "--id", "1", "--health"])
        .arg(format!("127.0.0.1:{health}"))
        .current_dir(d)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

#[test]
fn identities_of_an_offline_ca_are_issued_renewed_and_picked_up_on_restart() {
    let _serial = crate::common::one_network_at_a_time();
    let d = dir("rotation", "offline-ca");
    std::fs::write(d.join("triangle.toml"), SCENARIO).unwrap();
    let router = free_port();
    std::fs::write(
        d.join("network.toml"),
        format!(
            r#"
network = "rotated"
scenario = "triangle.toml"
[node]
rate_hz = 200.0
startup_timeout_ms = 300
[security]
certs = "ids"
[zenoh]
connect = ["tls/127.0.0.1:{router}"]
"#
        ),
    )
    .unwrap();
    // the CA, elsewhere; the identities, without its key
    let (code, _, err) = run(
        &["certs", "init", "--config", "network.toml", "--out", "ca"],
        &d,
    );
    assert_eq!(code, 0, "{err}");
    for (who, days) in [("router", "825"), ("node-1", "10")] {
        let (code, _, err) = run(&issue(who, &["--days", days]), &d);
        assert_eq!(code, 0, "{who}: {err}");
    }
    let ca_key = std::fs::read_to_string(d.join("ca/ca.key")).unwrap();
    for f in files(&d.join("ids")) {
        assert_ne!(f.file_name().and_then(|n| n.to_str()), Some("ca.key"));
        let text = std::fs::read_to_string(&f).unwrap_or_default();
        assert!(
            !text.contains(ca_key.trim()),
            "{} holds the CA key",
            f.display()
        );
    }
    // what the network does not have: refused in one line
    for who in ["node-4", "sensor-4", "router-a"] {
        let (code, _, err) = run(&issue(who, &[]), &d);
        assert_eq!(code, 2, "{who}: {err}");
        assert!(
            err.contains(&format!("`{who}` is not an identity")),
            "{err}"
        );
        assert_eq!(err.trim().lines().count(), 1, "{err}");
    }
    // the quick start beside the subcommands, unchanged
    let (code, _, err) = run(&["certs", "--config", "network.toml", "--out", "quick"], &d);
    assert_eq!(code, 0, "{err}");
    assert!(d.join("quick/node-3/key.pem").is_file() && d.join("quick/token").is_file());

    let node1 = tls_files(&d.join("ids"), &Identity::Node(1));
    let now = SystemTime::now();
    let before = check_identity(&node1, &Identity::Node(1), now).expect("node-1's files");
    assert!(before.not_after < now + 11 * DAY);
    let old_key = std::fs::read(&node1.key).unwrap();

    let mut children = Children(Vec::new());
    children.0.push(
        bin()
            .args(["router", "--config", "network.toml", "--listen"])
            .arg(format!("tls/127.0.0.1:{router}"))
            .current_dir(&d)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let health = free_port();
    children.0.push(node(&d, health));
    healthy(health, Duration::from_secs(30)).expect("node 1 links with its issued identity");

    // renew what expires within 30 days: node-1, not the router
    let args = [
        "certs",
        "renew",
        "--ca-key",
        "ca/ca.key",
        "--out",
        "ids",
        "--within-days",
        "30",
        "--days",
        "100",
    ];
    let (code, out, err) = run(&args, &d);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("renewed node-1"), "{out}");
    assert!(
        out.contains("left router") && out.contains("not due"),
        "{out}"
    );
    let after = check_identity(&node1, &Identity::Node(1), SystemTime::now()).expect("renewed");
    assert!(after.not_after > now + 99 * DAY, "{after:?}");
    assert_ne!(std::fs::read(&node1.key).unwrap(), old_key, "a new key");

    // a restart takes the renewed files, and links again
    let (ok, _, err) = stop(children.0.remove(1), Duration::from_secs(30));
    assert!(ok, "{err}");
    let health = free_port();
    children.0.push(node(&d, health));
    healthy(health, Duration::from_secs(30)).expect("node 1 links with its renewed identity");
    for child in children.0.drain(..).rev().collect::<Vec<_>>() {
        let (ok, _, err) = stop(child, Duration::from_secs(30));
        assert!(ok, "{err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    let _ = std::fs::remove_dir_all(&d);
}
