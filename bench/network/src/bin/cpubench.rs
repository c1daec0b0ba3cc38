//! `cpubench`: the CPU a node costs per iteration, free-running at a sensor's pace, in the
//! two ways the project runs nodes, beside the simulator's figure for the same scheme, all in
//! one run:
//!
//! - `diffusion run --no-dashboard --no-api`: the 7 nodes of the paper network in one process
//!   (they share the router's zenoh session); its `CPU:` line, the process's CPU while the
//!   nodes ran ÷ node-iterations;
//! - 7 `diffusion node` processes, one per node, peers in a loopback TCP clique (what a
//!   deployment runs, without TLS): each report's `cpu_us_per_iteration` (the whole process,
//!   start-up included), the median, lowest and highest of the 7;
//! - the simulator: one trial of the same scheme in this process, CPU ÷ node-iterations.
//!
//! ```sh
//! cargo build --release --workspace --locked --all-targets
//! target/release/cpubench --iterations 6000      # with CARGO_TARGET_DIR set, the binaries are there
//! ```

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use clap::Parser;
use diffusion_estimator::Scenario;
use diffusion_harness::{scheme_index, simulated_mean_msd};

#[derive(Debug, Parser)]
#[command(
    about = "CPU per node-iteration of diffusion run and of diffusion node processes, beside the simulator's"
)]
struct Args {
    /// Iterations per node.
    #[arg(long, default_value_t = 6000, value_parser = clap::value_parser!(u64).range(100..))]
    iterations: u64,
    /// Free-running pace, Hz.
    #[arg(long, default_value_t = 1000.0)]
    rate_hz: f64,
    /// Schemes of paper-fig3 (labels, comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "full,single-bit-sign")]
    schemes: Vec<String>,
    /// The `diffusion` binary (default: beside this one).
    #[arg(long)]
    diffusion: Option<PathBuf>,
}

fn free_port() -> Result<u16> {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").context("a free loopback port")?;
    Ok(listener.local_addr()?.port())
}

/// `diffusion run`'s CPU µs per node-iteration (its `CPU:` line).
fn in_process(bin: &Path, scheme: &str, args: &Args) -> Result<f64> {
    let out = Command::new(bin)
        .args(["run", "--no-dashboard", "--no-api", "--scheme", scheme])
        .args(["--iterations", &args.iterations.to_string()])
        .args(["--rate-hz", &args.rate_hz.to_string()])
        .args(["--network", &format!("cpubench-{}", std::process::id())])
        .args(["--zenoh-listen", &format!("tcp/127.0.0.1:{}", free_port()?)])
        .stderr(Stdio::null())
        .output()
        .context("running diffusion run")?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    if !out.status.success() {
        bail!("diffusion run failed: {stdout}");
    }
    let line = stdout
        .lines()
        .find(|l| l.starts_with("CPU:"))
        .ok_or_else(|| anyhow!("no CPU line in: {stdout}"))?;
    // "... , 12.3 µs per node-iteration"
    let value = line
        .rsplit(", ")
        .next()
        .and_then(|t| t.split_whitespace().next())
        .and_then(|v| v.parse::<f64>().ok())
        .ok_or_else(|| anyhow!("unreadable CPU line: {line}"))?;
    Ok(value)
}

/// Each `diffusion node` process's CPU µs per iteration, by node id.
fn processes(bin: &Path, scheme: &str, args: &Args, dir: &Path) -> Result<Vec<f64>> {
    let network = format!("cpubench-{}-{scheme}", std::process::id());
    let file = dir.join(format!("{network}.toml"));
    std::fs::write(
        &file,
        format!(
            "network = \"{network}\"\nscenario = \"paper-fig3\"\nscheme = \"{scheme}\"\n\
             iterations = {}\n[node]\nmode = \"free-running\"\nrate_hz = {}\n\
             startup_timeout_ms = 30000\n[zenoh]\nmode = \"peer\"\n",
            args.iterations, args.rate_hz
        ),
    )
    .with_context(|| format!("writing {}", file.display()))?;
    let nodes = Scenario::paper_fig3().nodes();
    let ports = (0..nodes)
        .map(|_| free_port())
        .collect::<Result<Vec<_>>>()?;
    let mut children = Vec::new();
    for k in 0..nodes {
        let mut cmd = Command::new(bin);
        cmd.arg("node")
            .arg("--config")
            .arg(&file)
            .args(["--id", &(k + 1).to_string()])
            .args(["--listen", &format!("tcp/127.0.0.1:{}", ports[k])]);
        for p in &ports[..k] {
            cmd.args(["--connect", &format!("tcp/127.0.0.1:{p}")]);
        }
        cmd.stdout(Stdio::piped()).stderr(Stdio::null());
        children.push(cmd.spawn().context("starting diffusion node")?);
    }
    let deadline = Instant::now()
        + Duration::from_secs(60)
        + Duration::from_secs_f64(args.iterations as f64 / args.rate_hz.max(1.0) * 3.0);
    let mut out = Vec::new();
    for mut child in children {
        while child.try_wait()?.is_none() {
            if Instant::now() > deadline {
                let _ = child.kill();
                bail!("a node did not finish in time");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let output = child.wait_with_output()?;
        let stdout = String::from_utf8_lossy(&output.stdout);
        let report: serde_json::Value = stdout
            .lines()
            .last()
            .map(serde_json::from_str)
            .transpose()?
            .ok_or_else(|| anyhow!("no report"))?;
        out.push(
            report["cpu_us_per_iteration"]
                .as_f64()
                .ok_or_else(|| anyhow!("no cpu_us_per_iteration in {report}"))?,
        );
    }
    Ok(out)
}

/// The simulator's CPU µs per node-iteration for one trial (best of three).
fn simulator(scheme: usize, iterations: u64) -> f64 {
    let scenario = Scenario::paper_fig3();
    let node_its = (scenario.nodes() as u64 * iterations) as f64;
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let (t0, c0) = (Instant::now(), diffusion_node::process_cpu_time());
        let _ = simulated_mean_msd(&scenario, scheme, 1, 1, 1..=iterations);
        let cpu = diffusion_node::process_cpu_time()
            .zip(c0)
            .map(|(b, a)| b.saturating_sub(a))
            .unwrap_or_default()
            // the tick is 10 ms: a trial this short reads as its wall time
            .max(t0.elapsed());
        best = best.min(cpu.as_secs_f64() * 1e6 / node_its);
    }
    best
}

fn main() -> Result<()> {
    let args = Args::parse();
    let bin = match &args.diffusion {
        Some(p) => p.clone(),
        None => std::env::current_exe()?
            .parent()
            .ok_or_else(|| anyhow!("no directory of this binary"))?
            .join("diffusion"),
    };
    if !bin.is_file() {
        bail!(
            "{} not found (build it, or pass --diffusion)",
            bin.display()
        );
    }
    let dir = std::env::temp_dir().join(format!("cpubench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let fig3 = Scenario::paper_fig3();
    println!(
        "cpubench: paper-fig3, free-running at {} Hz, {} iterations per node; CPU per node-iteration in µs (process user + system time)",
        args.rate_hz, args.iterations
    );
    println!(
        "{:<22} {:>10} {:>14} {:>26}",
        "scheme", "simulator", "diffusion run", "diffusion node ×7 med (min-max)"
    );
    for label in &args.schemes {
        let scheme = scheme_index(&fig3, label)
            .ok_or_else(|| anyhow!("paper-fig3 has no scheme {label}"))?;
        let sim = simulator(scheme, args.iterations);
        let run = in_process(&bin, label, &args)
            .map_or_else(|e| format!("failed: {e:#}"), |v| format!("{v:.1}"));
        let procs = match processes(&bin, label, &args, &dir) {
            Ok(mut v) => {
                v.sort_by(f64::total_cmp);
                format!("{:.1} ({:.1}-{:.1})", v[v.len() / 2], v[0], v[v.len() - 1])
            }
            Err(e) => format!("failed: {e:#}"),
        };
        println!("{label:<22} {sim:>10.3} {run:>14} {procs:>26}");
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
