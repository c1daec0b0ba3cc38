//! `diffusion deploy compose --hosts` as an operator runs it: the paper network over two
//! hosts. Each host's directory holds its compose file and the identities of exactly the
//! services that file runs (no other key, no CA key); the stack file names a secret for each
//! and every one exists; regenerating keeps every identity; moving a node to the other host
//! is refused until `--force`, which takes its key off the host that no longer runs it.

use std::collections::BTreeSet;
use std::path::Path;
use std::process::Output;

use crate::common::{assert_usage_error, bin, dir};

fn deploy(out: &Path, extra: &[&str]) -> Output {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    bin()
        .args(["deploy", "compose", "--config"])
        .arg(repo.join("config/docker/network.toml"))
        .args(["--hosts", "alpha=127.0.0.1,beta=localhost", "--out"])
        .arg(out)
        .args(extra)
        .output()
        .unwrap()
}

/// The identities of the directories under `dir`.
fn listed(dir: &Path) -> BTreeSet<String> {
    std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default()
}

/// The identities a compose file mounts (`./identities/<id>:/certs/<id>:ro`).
fn mounted(compose: &str) -> BTreeSet<String> {
    compose
        .lines()
        .filter_map(|l| l.trim().strip_prefix("- ./identities/"))
        .filter_map(|l| l.split(':').next())
        .map(String::from)
        .collect()
}

/// Every file under `dir`, relative to it.
fn files_under(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p.strip_prefix(dir).unwrap().display().to_string());
            }
        }
    }
    out
}

fn ok(o: &Output) -> String {
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{err}");
    err
}

#[test]
fn each_host_holds_its_own_identities_only() {
    let out = dir("deploy-hosts", "two");
    let said = ok(&deploy(&out, &["--sensor", "2"]));
    assert!(said.contains("alpha (127.0.0.1): "), "{said}");
    for host in ["alpha", "beta"] {
        let root = out.join("hosts").join(host);
        let compose = std::fs::read_to_string(root.join("docker-compose.yml")).unwrap();
        let ids = listed(&root.join("identities"));
        assert_eq!(ids, mounted(&compose), "{host}: bundle = services");
        assert!(!ids.is_empty());
        for f in files_under(&root) {
            assert!(!f.ends_with("ca.key"), "{host}: {f}");
        }
        assert!(root.join("config/network.toml").exists());
    }
    let alpha = listed(&out.join("hosts/alpha/identities"));
    let beta = listed(&out.join("hosts/beta/identities"));
    assert!(alpha.is_disjoint(&beta), "{alpha:?} {beta:?}");
    assert!(alpha.contains("router-a") && beta.contains("router-b"));
    assert!(alpha.contains("node-1") && beta.contains("node-2") && beta.contains("sensor-2"));
    assert!(alpha.contains("control") && alpha.contains("dashboard"));
    assert_eq!(alpha.len() + beta.len(), 2 + 2 + 7 + 1);
    // the routers are reached at their hosts' addresses, one port each
    let network = std::fs::read_to_string(out.join("hosts/beta/config/network.toml")).unwrap();
    assert!(network.contains("a = \"tls/127.0.0.1:7447\""), "{network}");
    assert!(network.contains("b = \"tls/localhost:7448\""), "{network}");
    // the stack: every secret it names is a file there
    let stack = std::fs::read_to_string(out.join("stack.yml")).unwrap();
    let secrets: Vec<&str> = stack
        .lines()
        .filter_map(|l| l.trim().strip_prefix("file: ./"))
        .collect();
    assert!(secrets.len() > 20, "{secrets:?}");
    for f in &secrets {
        assert!(out.join(f).is_file(), "{f}");
    }
    assert!(!stack.contains("./config") && !stack.contains(":/etc/diffusion"));
    assert!(stack.contains("node.labels.diffusion.host.beta == true"));
    let stack_network = std::fs::read_to_string(out.join("stack/network.toml")).unwrap();
    assert!(stack_network.contains("b = \"tls/router-b:7448\""));

    // again: everything kept, the same files
    let said = ok(&deploy(&out, &["--sensor", "2"]));
    assert!(said.contains("0 issued, 13 kept"), "{said}");
    assert_eq!(
        std::fs::read_to_string(out.join("stack.yml")).unwrap(),
        stack
    );

    // node 1 to beta: its key must leave alpha, which only --force does
    let moved = ["--sensor", "2", "--place", "node-1=beta"];
    assert_usage_error(&deploy(&out, &moved), "exists and differs", &"moved");
    let moved_forced = ["--sensor", "2", "--place", "node-1=beta", "--force"];
    let said = ok(&deploy(&out, &moved_forced));
    assert!(
        said.contains("1 issued") && said.contains("1 removed"),
        "{said}"
    );
    assert!(!out.join("hosts/alpha/identities/node-1").exists());
    assert!(out.join("hosts/beta/identities/node-1/key.pem").exists());

    // placements that cannot be
    assert_usage_error(
        &deploy(&out, &["--place", "node-9=beta"]),
        "not an identity",
        &"node-9",
    );
    assert_usage_error(
        &deploy(&out, &["--place", "node-1=gamma"]),
        "not one of --hosts",
        &"gamma",
    );
    let _ = std::fs::remove_dir_all(&out);
}
