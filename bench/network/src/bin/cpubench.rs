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
//! - the simulator: one trial of the same scheme in this process, CPU ÷ node-iterations;
//! - zenoh's own floor: 7 bare zenoh peers (this binary, `--floor-peer`) in the same clique,
//!   each publishing one message of the update's size per iteration on its key to the same
//!   neighbours, received into a bounded queue and drained by a task as a node does, and
//!   nothing else: what the messages alone cost a process, per iteration.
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
    /// Payload bytes of the floor's messages (a `full` update of paper-fig3 is about 70).
    #[arg(long, default_value_t = 72)]
    floor_bytes: usize,
    /// Internal: run as bare zenoh peer K (1-based) of the floor measurement.
    #[arg(long, hide = true)]
    floor_peer: Option<usize>,
    /// Internal: the floor peers' loopback ports, in node order.
    #[arg(long, hide = true, value_delimiter = ',')]
    floor_ports: Vec<u16>,
    /// Internal: the floor's key prefix.
    #[arg(long, hide = true, default_value = "cpubench/floor")]
    floor_prefix: String,
}

fn free_port() -> Result<u16> {
    diffusion_node::loopback::free_port().context("a free loopback port")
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

/// One bare zenoh peer of the floor: the node's clique and message pattern, no estimation.
/// Prints its CPU µs per iteration (start-up included, as a node's report counts it).
fn floor_peer(k: usize, args: &Args) -> Result<()> {
    let topology = Scenario::paper_fig3().topology;
    let index = k
        .checked_sub(1)
        .filter(|&i| i < args.floor_ports.len())
        .ok_or_else(|| anyhow!("--floor-peer {k}: no such peer"))?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    let iterations = rt.block_on(async {
        // the node processes' clique: each connects to the peers before it
        let listen = [format!("tcp/127.0.0.1:{}", args.floor_ports[index])];
        let connect: Vec<String> = args.floor_ports[..index]
            .iter()
            .map(|p| format!("tcp/127.0.0.1:{p}"))
            .collect();
        let config = diffusion_node::loopback::peer_config(&listen, &connect)?;
        let session = zenoh::open(config)
            .await
            .map_err(|e| anyhow!("zenoh: {e}"))?;
        let key = |j: usize| format!("{}/{j}", args.floor_prefix);
        // as a node's links: one subscriber per neighbour into one bounded queue, drained by a task
        let (tx, mut rx) = tokio::sync::mpsc::channel::<(usize, Vec<u8>)>(1024);
        let mut subscribers = Vec::new();
        for (slot, &j) in topology.neighbours(index).iter().enumerate() {
            let tx = tx.clone();
            subscribers.push(
                session
                    .declare_subscriber(key(j + 1))
                    .callback(move |sample| {
                        let _ = tx.try_send((slot, sample.payload().to_bytes().into_owned()));
                    })
                    .await
                    .map_err(|e| anyhow!("zenoh: {e}"))?,
            );
        }
        drop(tx);
        let drain = tokio::spawn(async move { while rx.recv().await.is_some() {} });
        let publisher = session
            .declare_publisher(key(k))
            .await
            .map_err(|e| anyhow!("zenoh: {e}"))?;
        let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / args.rate_hz.max(1.0)));
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let payload = vec![0x5au8; args.floor_bytes];
        for _ in 0..args.iterations {
            tick.tick().await;
            publisher
                .put(payload.clone())
                .await
                .map_err(|e| anyhow!("zenoh: {e}"))?;
        }
        // the neighbours' last messages
        tokio::time::sleep(Duration::from_millis(200)).await;
        drop(subscribers);
        drop(publisher);
        let _ = tokio::time::timeout(Duration::from_secs(3), session.close()).await;
        let _ = drain.await;
        anyhow::Ok(args.iterations)
    })?;
    let cpu = diffusion_node::process_cpu_time().ok_or_else(|| anyhow!("no process CPU time"))?;
    println!("{}", cpu.as_secs_f64() * 1e6 / iterations as f64);
    Ok(())
}

/// Zenoh's floor: the 7 bare peers' CPU µs per iteration.
fn floor(args: &Args) -> Result<Vec<f64>> {
    let me = std::env::current_exe()?;
    let nodes = Scenario::paper_fig3().nodes();
    let ports = (0..nodes)
        .map(|_| free_port())
        .collect::<Result<Vec<_>>>()?;
    let ports_arg = ports
        .iter()
        .map(u16::to_string)
        .collect::<Vec<_>>()
        .join(",");
    let prefix = format!("cpubench/{}/floor", std::process::id());
    let children = (1..=nodes)
        .map(|k| {
            Command::new(&me)
                .args(["--floor-peer", &k.to_string(), "--floor-ports", &ports_arg])
                .args([
                    "--floor-prefix",
                    &prefix,
                    "--floor-bytes",
                    &args.floor_bytes.to_string(),
                ])
                .args(["--iterations", &args.iterations.to_string()])
                .args(["--rate-hz", &args.rate_hz.to_string()])
                .stdout(Stdio::piped())
                .stderr(Stdio::null())
                .spawn()
                .context("starting a floor peer")
        })
        .collect::<Result<Vec<_>>>()?;
    children
        .into_iter()
        .map(|child| {
            let out = child.wait_with_output()?;
            let text = String::from_utf8_lossy(&out.stdout);
            text.trim()
                .parse::<f64>()
                .map_err(|_| anyhow!("a floor peer said: {text}"))
        })
        .collect()
}

/// Median, lowest and highest.
fn spread(mut v: Vec<f64>) -> String {
    v.sort_by(f64::total_cmp);
    format!("{:.1} ({:.1}-{:.1})", v[v.len() / 2], v[0], v[v.len() - 1])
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
    if let Some(k) = args.floor_peer {
        return floor_peer(k, &args);
    }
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
    let floor = floor(&args).map_or_else(|e| format!("failed: {e:#}"), spread);
    println!(
        "zenoh's floor (7 bare peers, one {}-byte message per iteration to the same neighbours): {floor} µs",
        args.floor_bytes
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
            Ok(v) => spread(v),
            Err(e) => format!("failed: {e:#}"),
        };
        println!("{label:<22} {sim:>10.3} {run:>14} {procs:>26}");
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
