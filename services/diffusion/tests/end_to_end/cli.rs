//! The `diffusion` binary against its public contract (docs/contract.md): output files, flags, and
//! one-line errors with a non-zero exit for bad input.

use std::path::{Path, PathBuf};
use std::process::Output;

use crate::common::{assert_usage_error, bin};

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("diffusion-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn simulate(args: &[&str], out: &Path) -> Output {
    bin()
        .arg("simulate")
        .args(args)
        .arg("--out")
        .arg(out)
        .arg("--quiet")
        .output()
        .unwrap()
}

fn repo_file(rel: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(rel)
        .to_string_lossy()
        .into_owned()
}

#[test]
fn simulate_writes_the_contract_files() {
    let out = tmp("fig3");
    let o = simulate(
        &[
            "--scenario",
            "paper-fig3",
            "--iterations",
            "120",
            "--trials",
            "3",
            "--seed",
            "5",
        ],
        &out,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(out.join("msd.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "iteration,no-cooperation,full,reduced-dim-r1,single-bit-sign,single-bit-projection"
    );
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 120);
    for (t, row) in rows.iter().enumerate() {
        let cells: Vec<&str> = row.split(',').collect();
        assert_eq!(cells[0], (t + 1).to_string());
        assert!(
            cells[1..]
                .iter()
                .all(|c| c.parse::<f64>().unwrap().is_finite())
        );
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let full = &summary["schemes"]["full"];
    assert_eq!(full["payload_bits_per_node_iteration"], 384);
    assert!(full["steady_state_msd_db"].is_f64());
    assert_eq!(
        summary["schemes"]["single-bit-sign"]["payload_bits_per_node_iteration"],
        1
    );
    assert_eq!(
        summary["schemes"]["reduced-dim-r1"]["payload_bits_per_node_iteration"],
        64
    );
    assert_eq!(summary["trials"], 3);
    let png = std::fs::read(out.join("msd.png")).unwrap();
    assert!(png.len() > 10_000 && png.starts_with(b"\x89PNG"));
}

#[test]
fn results_do_not_depend_on_threads_and_file_equals_builtin() {
    let a = tmp("threads1");
    let b = tmp("threads2");
    let c = tmp("file");
    let common = ["--iterations", "80", "--trials", "5", "--seed", "9"];
    let one: Vec<&str> = ["--scenario", "paper-fig3", "--threads", "1"]
        .into_iter()
        .chain(common)
        .collect();
    let two: Vec<&str> = ["--scenario", "paper-fig3", "--threads", "2"]
        .into_iter()
        .chain(common)
        .collect();
    let paper = repo_file("scenarios/paper.toml");
    let file: Vec<&str> = ["--scenario", paper.as_str()]
        .into_iter()
        .chain(common)
        .collect();
    assert!(simulate(&one, &a).status.success());
    assert!(simulate(&two, &b).status.success());
    assert!(simulate(&file, &c).status.success());
    let csv = |d: &Path| std::fs::read_to_string(d.join("msd.csv")).unwrap();
    assert_eq!(csv(&a), csv(&b));
    assert_eq!(csv(&a), csv(&c));
}

/// The frontier scenario: the schemes beyond the paper, the second plot, and the bits each
/// scheme needs to come within 1 dB of `full`'s steady state (the 1-bit adaptive scheme within
/// 2x full's iterations: issue 7's target, on 20 trials).
#[test]
fn frontier_reports_bits_to_full() {
    let out = tmp("frontier");
    let o = simulate(
        &[
            "--scenario",
            "frontier",
            "--iterations",
            "1500",
            "--trials",
            "20",
        ],
        &out,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(out.join("msd.csv")).unwrap();
    assert_eq!(
        csv.lines().next().unwrap(),
        "iteration,full,reduced-dim-r1,single-bit-sign,single-bit-projection,partial-diffusion-c1,quantized-differential-b2,adaptive-single-bit,batched-single-bit-x4,batched-single-bit-x16"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let schemes = &summary["schemes"];
    let full_t = schemes["full"]["iterations_to_within_1db_of_full"]
        .as_u64()
        .unwrap();
    assert_eq!(
        schemes["full"]["payload_bits_to_within_1db_of_full"],
        full_t * 384
    );
    let adaptive = &schemes["adaptive-single-bit"];
    assert_eq!(adaptive["payload_bits_per_node_iteration"], 1);
    let t = adaptive["iterations_to_within_1db_of_full"]
        .as_u64()
        .unwrap();
    assert_eq!(adaptive["payload_bits_to_within_1db_of_full"], t);
    assert!(t <= 2 * full_t, "adaptive-single-bit {t} vs full {full_t}");
    let batched = &schemes["batched-single-bit-x16"];
    assert_eq!(batched["batch"], 16);
    assert_eq!(batched["messages_per_node_iteration"], 1.0 / 16.0);
    assert_eq!(
        schemes["quantized-differential-b2"]["payload_bits_per_node_iteration"],
        12
    );
    assert_eq!(schemes["quantized-differential-b2"]["bits"], 2);
    // the paper's single-bit-sign is far slower (or not there at all in 1500 iterations)
    assert!(
        schemes["single-bit-sign"]["iterations_to_within_1db_of_full"]
            .as_u64()
            .is_none_or(|s| s > 10 * full_t)
    );
    for name in ["msd.png", "msd_vs_bits.png"] {
        let png = std::fs::read(out.join(name)).unwrap();
        assert!(png.len() > 10_000 && png.starts_with(b"\x89PNG"), "{name}");
    }
}

#[test]
fn fig4_columns() {
    let out = tmp("fig4");
    let o = simulate(
        &[
            "--scenario",
            "paper-fig4",
            "--iterations",
            "30",
            "--trials",
            "2",
        ],
        &out,
    );
    assert!(o.status.success());
    let csv = std::fs::read_to_string(out.join("msd.csv")).unwrap();
    assert_eq!(
        csv.lines().next().unwrap(),
        "iteration,full,reduced-dim-r1,reduced-dim-r2,reduced-dim-r3,reduced-dim-r4,reduced-dim-r5,reduced-dim-r6"
    );
}

#[test]
fn analyze_prints_stability_and_theory() {
    let o = bin()
        .args(["analyze", "--scenario", "paper-fig3"])
        .output()
        .unwrap();
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let full = &v["schemes"]["full"];
    assert!(full["spectral_radius"].as_f64().unwrap() < 1.0);
    assert_eq!(full["mean_stable"], true);
    let theory = full["theory_steady_state_msd_db"].as_f64().unwrap();
    assert!((-18.0..-16.5).contains(&theory), "{theory}");
    assert!(v["schemes"]["no-cooperation"]["theory_steady_state_msd_db"].is_f64());
    assert!(v["schemes"]["single-bit-sign"]["theory_steady_state_msd_db"].is_null());
}

/// Scenario text with the paper network and one scheme line.
fn scenario_with(dir: &Path, name: &str, body: &str) -> String {
    let path = dir.join(name);
    std::fs::write(&path, body).unwrap();
    path.to_string_lossy().into_owned()
}

const NET: &str =
    "[topology]\nkind = \"paper\"\n[combination]\nrule = \"scaled-metropolis\"\nalpha = 0.1\n";

#[test]
fn unstable_settings_are_reported() {
    let dir = tmp("unstable");
    let f = scenario_with(
        &dir,
        "u.toml",
        &format!("{NET}[[scheme]]\nname = \"full\"\nmu = 30.0\n"),
    );
    let o = bin().args(["analyze", "--scenario", &f]).output().unwrap();
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["schemes"]["full"]["mean_stable"], false);
    assert!(v["schemes"]["full"]["spectral_radius"].as_f64().unwrap() > 1.0);
}

#[test]
fn bad_input_is_a_one_line_error() {
    let dir = tmp("bad");
    let scheme = |s: &str| format!("{NET}{s}");
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec!["--scenario".into(), "no-such-thing".into()],
            "unknown scenario",
        ),
        (
            vec![
                "--scenario".into(),
                scenario_with(&dir, "a.toml", "this is [not toml"),
            ],
            "a.toml, line 1",
        ),
        (
            vec![
                "--scenario".into(),
                scenario_with(
                    &dir,
                    "b.toml",
                    &scheme("colour = 1\n[[scheme]]\nname = \"full\"\nmu = 0.3\n"),
                ),
            ],
            "unknown field `colour`",
        ),
        (
            vec![
                "--scenario".into(),
                scenario_with(
                    &dir,
                    "c.toml",
                    &scheme("[[scheme]]\nname = \"reduced-dim\"\nr = 9\nmu = 0.3\n"),
                ),
            ],
            "r = 9 must be in 1..=6",
        ),
        (
            vec![
                "--scenario".into(),
                scenario_with(
                    &dir,
                    "d.toml",
                    &scheme("[[scheme]]\nname = \"full\"\nmu = -0.3\n"),
                ),
            ],
            "mu of full must be positive",
        ),
        (
            vec![
                "--scenario".into(),
                scenario_with(
                    &dir,
                    "e.toml",
                    "[topology]\nkind = \"edges\"\nnodes = 3\nedges = [[1, 2]]\n[combination]\nrule = \"uniform\"\n[[scheme]]\nname = \"full\"\nmu = 0.3\n",
                ),
            ],
            "disconnected",
        ),
        (
            vec![
                "--scenario".into(),
                scenario_with(
                    &dir,
                    "f.toml",
                    "[topology]\nkind = \"edges\"\nnodes = 2\nedges = [[1, 2]]\n[combination]\nrule = \"matrix\"\nrows = [[0.9, 0.3], [0.5, 0.5]]\n[[scheme]]\nname = \"full\"\nmu = 0.3\n",
                ),
            ],
            "not 1",
        ),
        (
            vec![
                "--scenario".into(),
                scenario_with(
                    &dir,
                    "g.toml",
                    &scheme("[[scheme]]\nname = \"single-bit-sign\"\nmu = 0.3\nsigma = 0.0\n"),
                ),
            ],
            "sigma of single-bit-sign must be positive",
        ),
        (
            vec!["--trials".into(), "0".into()],
            "--trials must be at least 1",
        ),
        (
            vec!["--scenario".into(), "/nonexistent/dir/x.toml".into()],
            "cannot read scenario file",
        ),
    ];
    for (args, want) in cases {
        let o = simulate(
            &args.iter().map(String::as_str).collect::<Vec<_>>(),
            &dir.join("out"),
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
        assert_eq!(
            err.trim_end().lines().count(),
            1,
            "{args:?}: not one line: {err}"
        );
        assert!(
            err.starts_with("error: ") && err.contains(want),
            "{args:?}: {err:?} lacks {want:?}"
        );
    }
}

/// `run` and `node` refuse bad flags and files with one line and exit 2, before opening any
/// network.
#[test]
fn run_and_node_refuse_bad_input() {
    let dir = tmp("run-bad");
    let net = dir.join("net.toml");
    std::fs::write(&net, "scheme = \"single-bit-sign\"\n").unwrap();
    let bad_net = dir.join("bad.toml");
    std::fs::write(&bad_net, "[node]\nmode = \"warp\"\n").unwrap();
    let net = net.to_string_lossy().into_owned();
    let bad_net = bad_net.to_string_lossy().into_owned();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["run", "--scheme", "fast"], "not in scenario"),
        (vec!["run", "--scenario", "nope"], "unknown scenario"),
        (vec!["run", "--iterations", "0"], "--iterations"),
        (vec!["run", "--rate-hz=-5"], "--rate-hz"),
        (
            vec!["run", "--rrd", "/nonexistent/dir/x.rrd"],
            "does not exist",
        ),
        (
            vec!["node", "--config", "/nonexistent.toml", "--id", "1"],
            "cannot read",
        ),
        (vec!["node", "--config", &net, "--id", "8"], "1..=7"),
        (vec!["node", "--config", &net, "--id", "0"], "1..=7"),
        (
            vec!["node", "--config", &bad_net, "--id", "1"],
            "unknown variant",
        ),
    ];
    // a control state file that is not one: named, and left as it is
    let corrupt = dir.join("control.json");
    std::fs::write(&corrupt, "{\"format\": 1, \"netw").unwrap();
    let corrupt = corrupt.to_string_lossy().into_owned();
    let cases = cases.into_iter().chain([
        (
            // the control API on a LAN address without a token (no --insecure)
            vec!["control", "--config", &net, "--api", "0.0.0.0:0"],
            "refusing to serve the control API",
        ),
        (
            vec![
                "control",
                "--config",
                &net,
                "--api",
                "127.0.0.1:0",
                "--state",
                &corrupt,
            ],
            "not a control state file",
        ),
    ]);
    for (args, needle) in cases {
        let o = bin()
            .args(&args)
            .env_remove("DIFFUSION_API_TOKEN")
            .output()
            .unwrap();
        assert_usage_error(&o, needle, &args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
    assert_eq!(
        std::fs::read_to_string(&corrupt).unwrap(),
        "{\"format\": 1, \"netw",
        "the corrupt state file was overwritten"
    );
}

/// `diffusion run --iterations N` runs the paper network over zenoh and stops by itself with
/// a summary; a lockstep run reports exactly N iterations on every node. With `--rrd` the
/// dashboard records every iteration of `network/msd_db` to the file.
#[test]
fn run_stops_after_its_iterations() {
    let _serial = crate::common::one_network_at_a_time();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let dir = std::env::temp_dir().join(format!("diffusion-cli-run-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rrd = dir.join("run.rrd");
    let o = bin()
        .args([
            "run",
            "--iterations",
            "200",
            "--lockstep",
            "--scheme",
            "reduced-dim-r1",
        ])
        .args(["--zenoh-listen", &format!("tcp/127.0.0.1:{port}")])
        .args(["--api", "127.0.0.1:0"])
        .arg("--rrd")
        .arg(&rrd)
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(out.contains("reduced-dim-r1: network MSD"), "{out}");
    assert_eq!(out.matches(": 200 iterations").count(), 7, "{out}");
    assert!(
        out.contains("network/msd_db: 200 values up to iteration 200"),
        "one network MSD value per iteration: {out}"
    );
    assert!(out.contains("saved to"), "{out}");
    // neighbours that finished their rounds leaving is not news: a run that ends is quiet
    assert!(!err.contains("is gone"), "{err}");
    assert!(
        std::fs::metadata(&rrd).unwrap().len() > 1000,
        "a recording was written"
    );
    assert!(!err.contains("panicked"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Without a `rerun` viewer on PATH, `diffusion run` serves the web viewer itself and prints
/// where to open it.
#[test]
fn run_without_a_viewer_serves_the_web_viewer() {
    let _serial = crate::common::one_network_at_a_time();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let empty = std::env::temp_dir().join(format!("diffusion-no-path-{}", std::process::id()));
    std::fs::create_dir_all(&empty).unwrap();
    let o = bin()
        .env("PATH", &empty)
        .args(["run", "--iterations", "300", "--rate-hz", "500"])
        .args(["--zenoh-listen", &format!("tcp/127.0.0.1:{port}")])
        .args(["--api", "127.0.0.1:0"])
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("dashboard: open http://127.0.0.1:"), "{err}");
    assert!(out.contains("full: network MSD"), "{out}");
    assert!(out.contains("dashboard: "), "{out}");
    // free-running nodes finish one after the other: the others do not announce it
    assert!(!err.contains("is gone"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let _ = std::fs::remove_dir_all(&empty);
}
