//! Three separate `diffusion node` processes on loopback TCP (each listens on its own port
//! and connects to the ones before it; multicast off) form a 3-node network from one network
//! file. In lockstep they reproduce the simulator's trial exactly; free-running they converge.

use std::path::Path;
use std::process::Stdio;

use crate::common::{Children, SCENARIO, dir, free_port};
use std::time::{Duration, Instant};

use diffusion_estimator::Scenario;
use diffusion_estimator::sim::Trial;

/// Starts nodes 1..=3 from `network.toml` in `dir` and returns their JSON reports.
fn run_three(dir: &Path, network_file: &str) -> Vec<serde_json::Value> {
    std::fs::write(dir.join("triangle.toml"), SCENARIO).unwrap();
    std::fs::write(dir.join("network.toml"), network_file).unwrap();
    let ports: Vec<u16> = (0..3).map(|_| free_port()).collect();
    let mut children = Children(Vec::new());
    for k in 0..3 {
        let mut cmd = crate::common::bin();
        cmd.arg("node")
            .arg("--config")
            .arg(dir.join("network.toml"))
            .args(["--id", &(k + 1).to_string()])
            .args(["--listen", &format!("tcp/127.0.0.1:{}", ports[k])]);
        for p in &ports[..k] {
            cmd.args(["--connect", &format!("tcp/127.0.0.1:{p}")]);
        }
        cmd.stdout(Stdio::piped()).stderr(Stdio::piped());
        children.0.push(cmd.spawn().unwrap());
    }
    let deadline = Instant::now() + Duration::from_secs(120);
    let mut reports = Vec::new();
    for child in &mut children.0 {
        while child.try_wait().unwrap().is_none() {
            assert!(Instant::now() < deadline, "nodes did not finish in time");
            std::thread::sleep(Duration::from_millis(50));
        }
    }
    for child in children.0.drain(..) {
        let out = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "node failed: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        let stdout = String::from_utf8_lossy(&out.stdout);
        let line = stdout.lines().last().expect("a report line");
        reports.push(serde_json::from_str(line).unwrap());
    }
    reports
}

fn estimate(report: &serde_json::Value) -> Vec<f64> {
    report["estimate"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[test]
fn three_processes_in_lockstep_equal_the_simulator() {
    let _serial = crate::common::one_network_at_a_time();
    let d = dir("procs", "lockstep");
    let reports = run_three(
        &d,
        r#"
network = "procs-lockstep"
scenario = "triangle.toml"
scheme = "single-bit-sign"
iterations = 300
[node]
mode = "lockstep"
"#,
    );
    // the scenario as the deployment runs it: with the network file's default resilience
    // (every node of the triangle has 2 neighbours), which the simulator runs too
    let file = diffusion_node::NetworkFile::load(&d.join("network.toml")).unwrap();
    let scenario = file.scenario().unwrap();
    assert!(scenario.schemes[1].resilience.is_on());
    let mut trial = Trial::new(&scenario, scenario.seed);
    trial.run(300);
    for r in &reports {
        let id = r["id"].as_u64().unwrap() as usize;
        assert_eq!(r["iterations"], 300);
        assert_eq!(
            estimate(r),
            trial.network(1).estimate(id - 1),
            "node {id} differs from the simulator"
        );
    }
}

#[test]
fn three_free_running_processes_converge() {
    let _serial = crate::common::one_network_at_a_time();
    let d = dir("procs", "free");
    let reports = run_three(
        &d,
        r#"
network = "procs-free"
scenario = "triangle.toml"
scheme = "full"
iterations = 1500
[node]
mode = "free-running"
rate_hz = 2000.0
"#,
    );
    let scenario = Scenario::from_toml(SCENARIO, "triangle", "triangle").unwrap();
    let trial = Trial::new(&scenario, scenario.seed);
    let start: f64 = trial.target().iter().map(|x| x * x).sum();
    for r in &reports {
        assert_eq!(r["iterations"], 1500);
        let msd = r["msd"].as_f64().unwrap();
        assert!(msd.is_finite());
        // from ||w_o||^2 (w = 0) down by more than 15 dB; the theory's steady state is
        // about 20 dB down for these settings
        assert!(
            10.0 * (msd / start).log10() < -15.0,
            "node {} did not converge: {msd} from {start}",
            r["id"]
        );
        assert!(r["updates_received"].as_u64().unwrap() > 2000);
    }
}
