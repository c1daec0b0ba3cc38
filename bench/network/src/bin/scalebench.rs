//! `scalebench`: the networked nodes of one process, free-running, at the paper's 7 nodes and
//! at 100 (the `frontier-rgg` network, `m = 10`), paced and unpaced (`rate_hz = 0`, as fast
//! as they can), each measured two ways in the same run:
//!
//! - `shared`: every node on one zenoh session, as `diffusion run` runs them (zenoh delivers
//!   between them in-process and routes everything to outside clients);
//! - `per-node`: one peer session per node, linked along the graph's edges over loopback TCP,
//!   what separate processes do (the baseline).
//!
//! For each run: node-iterations per second in total (from every node started to every node
//! done), the slowest and fastest node's rate, the process's CPU time per node-iteration
//! (user + system from `/proc/self/stat`, from the nodes' start to their end), the telemetry reports
//! the observer received against those the nodes sent, the updates dropped and the resyncs,
//! and the network MSD over the last third of the run against the simulator's trial of the
//! same seed (common random numbers). The simulator's own node-iterations per second and CPU
//! per node-iteration for the same network and scheme are printed beside them.
//!
//! ```sh
//! cargo build --release --workspace --locked --all-targets
//! target/release/scalebench                   # with CARGO_TARGET_DIR set, the binary is there
//! ```

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow};
use clap::Parser;
use diffusion_estimator::Scenario;
use diffusion_harness::{Harness, HarnessConfig, LinkPlan, db, scheme_index, simulated_mean_msd};
use diffusion_node::Mode;

#[derive(Debug, Parser)]
#[command(
    about = "Free-running nodes of one process at 7 and 100 nodes, shared session against one session per node"
)]
struct Args {
    /// Iterations of the 7-node runs.
    #[arg(long, default_value_t = 4000, value_parser = clap::value_parser!(u64).range(30..))]
    paper_iterations: u64,
    /// Iterations of the 100-node runs.
    #[arg(long, default_value_t = 1500, value_parser = clap::value_parser!(u64).range(30..))]
    rgg_iterations: u64,
    /// Paces to run (Hz; 0 = unpaced), comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1000,0")]
    rates: Vec<f64>,
    /// The scheme (a label both scenarios have).
    #[arg(long, default_value = "full")]
    scheme: String,
    /// Which session setups to run, comma-separated (`shared`, `per-node`).
    #[arg(long, value_delimiter = ',', default_value = "shared,per-node")]
    sessions: Vec<String>,
    /// Leave out the 100-node network.
    #[arg(long)]
    no_rgg: bool,
    /// Trial seed.
    #[arg(long, default_value_t = 3)]
    seed: u64,
}

/// User + system CPU time of this process (all threads).
fn cpu_time() -> Duration {
    diffusion_node::process_cpu_time().unwrap_or_default()
}

struct Figures {
    node_its_per_s: f64,
    slowest: f64,
    fastest: f64,
    cpu_us: f64,
    sent: u64,
    received: u64,
    dropped: u64,
    resyncs: u64,
    msd_db: f64,
    sim_db: f64,
}

async fn measure(
    scenario: &Arc<Scenario>,
    scheme: usize,
    iterations: u64,
    rate_hz: f64,
    links: LinkPlan,
    seed: u64,
    run: usize,
) -> Result<Figures> {
    let n = scenario.nodes();
    let mut config =
        HarnessConfig::new(format!("scalebench-{run}"), scenario.clone(), scheme, seed);
    config.mode = Mode::FreeRunning {
        rate_hz: (rate_hz > 0.0).then_some(rate_hz),
    };
    config.iterations = Some(iterations);
    config.links = links;
    config.history = iterations as usize;
    config.startup_timeout = Duration::from_secs(60);
    let harness = Harness::start(config).await.context("starting the nodes")?;
    let (start, cpu0) = (Instant::now(), cpu_time());
    let mut done: Vec<Option<Duration>> = vec![None; n];
    let limit = Duration::from_secs(600);
    while done.iter().any(Option::is_none) {
        for (k, d) in done.iter_mut().enumerate() {
            if d.is_none() && harness.is_finished(k) {
                *d = Some(start.elapsed());
            }
        }
        if start.elapsed() > limit {
            let _ = harness.stop().await;
            return Err(anyhow!("the nodes did not finish within {limit:?}"));
        }
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    let (wall, cpu) = (start.elapsed(), cpu_time().saturating_sub(cpu0));
    // the last reports may still be in flight
    let _ = harness
        .wait_until(
            |h| (0..n).all(|k| h.iteration(k) >= iterations),
            Duration::from_secs(5),
        )
        .await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    let from = iterations - iterations / 3;
    let nodes: Vec<usize> = (0..n).collect();
    let msd = harness.mean_msd(&nodes, from..=iterations);
    let received: u64 = (0..n).map(|k| harness.reports_received(k)).sum();
    let reports = harness.stop().await.context("stopping the nodes")?;
    let msd =
        msd.ok_or_else(|| anyhow!("no telemetry of every node over {from}..={iterations}"))?;
    let sim = simulated_mean_msd(scenario, scheme, seed, 1, from..=iterations)
        .map_err(|e| anyhow!("{e}"))?;
    let rates: Vec<f64> = done
        .iter()
        .map(|d| iterations as f64 / d.unwrap_or(wall).as_secs_f64())
        .collect();
    let node_its = (n as u64 * iterations) as f64;
    Ok(Figures {
        node_its_per_s: node_its / wall.as_secs_f64(),
        slowest: rates.iter().copied().fold(f64::INFINITY, f64::min),
        fastest: rates.iter().copied().fold(0.0, f64::max),
        cpu_us: cpu.as_secs_f64() * 1e6 / node_its,
        sent: reports.iter().map(|r| r.telemetry_reports).sum(),
        received,
        dropped: reports.iter().map(|r| r.counters.updates_dropped).sum(),
        resyncs: reports.iter().map(|r| r.counters.resyncs).sum(),
        msd_db: db(msd),
        sim_db: db(sim),
    })
}

/// The simulator on the same work: node-iterations per second and CPU µs per node-iteration
/// (one trial, best of three).
fn simulator(scenario: &Scenario, scheme: usize, iterations: u64, seed: u64) -> (f64, f64) {
    let node_its = (scenario.nodes() as u64 * iterations) as f64;
    let mut best = (0.0f64, f64::INFINITY);
    for _ in 0..3 {
        let (t0, c0) = (Instant::now(), cpu_time());
        let _ = simulated_mean_msd(scenario, scheme, seed, 1, 1..=iterations);
        // one thread: a trial shorter than the 10 ms tick reads as its wall time
        let wall = t0.elapsed();
        let cpu = cpu_time().saturating_sub(c0).max(wall);
        best.0 = best.0.max(node_its / wall.as_secs_f64());
        best.1 = best.1.min(cpu.as_secs_f64() * 1e6 / node_its);
    }
    best
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> Result<()> {
    let args = Args::parse();
    let mut networks = vec![(Arc::new(Scenario::paper_fig3()), args.paper_iterations)];
    if !args.no_rgg {
        networks.push((Arc::new(Scenario::frontier_rgg()), args.rgg_iterations));
    }
    let mut plans = Vec::new();
    for s in &args.sessions {
        plans.push(match s.as_str() {
            "shared" => ("shared", LinkPlan::Shared),
            "per-node" => ("per-node", LinkPlan::Neighbours),
            other => anyhow::bail!("unknown session setup {other:?} (shared, per-node)"),
        });
    }
    println!(
        "scalebench: free-running nodes in one process, scheme {}; CPU = process user+system time / node-iterations; MSD over the last third vs the simulator's trial of the same seed",
        args.scheme
    );
    println!(
        "{:<12} {:>5} {:>7} {:<9} {:>11} {:>9} {:>9} {:>8} {:>15} {:>8} {:>8} {:>9} {:>9}",
        "network",
        "nodes",
        "rate Hz",
        "sessions",
        "node-it/s",
        "slowest",
        "fastest",
        "CPU µs",
        "telemetry",
        "dropped",
        "resyncs",
        "MSD dB",
        "sim dB"
    );
    let mut run = 0;
    for (scenario, iterations) in &networks {
        let scheme = scheme_index(scenario, &args.scheme)
            .ok_or_else(|| anyhow!("{} has no scheme {}", scenario.name, args.scheme))?;
        let (sim_rate, sim_cpu) = simulator(scenario, scheme, *iterations, args.seed);
        println!(
            "{:<12} {:>5} {:>7} {:<9} {:>11.0} {:>9} {:>9} {:>8.3}   (the simulator, one trial)",
            scenario.name,
            scenario.nodes(),
            "-",
            "-",
            sim_rate,
            "",
            "",
            sim_cpu
        );
        for &rate in &args.rates {
            for &(name, plan) in &plans {
                run += 1;
                let line = match measure(scenario, scheme, *iterations, rate, plan, args.seed, run)
                    .await
                {
                    Ok(f) => format!(
                        "{:>11.0} {:>9.0} {:>9.0} {:>8.2} {:>15} {:>8} {:>8} {:>9.2} {:>9.2}",
                        f.node_its_per_s,
                        f.slowest,
                        f.fastest,
                        f.cpu_us,
                        format!("{}/{}", f.received, f.sent),
                        f.dropped,
                        f.resyncs,
                        f.msd_db,
                        f.sim_db
                    ),
                    Err(e) => format!("failed: {e:#}"),
                };
                println!(
                    "{:<12} {:>5} {:>7} {:<9} {line}",
                    scenario.name,
                    scenario.nodes(),
                    rate,
                    name
                );
            }
        }
    }
    Ok(())
}
