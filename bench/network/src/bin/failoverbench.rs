//! `failoverbench`: what a lost router and a connection flood cost the secured paper network,
//! in one process (the harness: two routers in a mesh, every node a mutual-TLS client listing
//! both, the nodes spread over them).
//!
//! - **Failover**, `--kills` times: the router holding more nodes is stopped; the time until
//!   every node (and the observer) is linked through the other, per kill (median and max);
//!   the network MSD around it: the worst 200-iteration window mean from the kill to 2 000
//!   iterations later, against the same statistic over the 2 000 iterations before the kill
//!   (the baseline of the same run: windows of a steady network fluctuate too). Then the
//!   router is started again and the network settles before the next kill.
//! - **Flood**, `--repeat` paired runs: the rate of the linked nodes (node-iterations per
//!   second) over `--flood-secs` without and then with a flood from 127.0.0.2 (3 000 idle TCP
//!   connections and 200 stalled TLS ClientHellos per router, every closed one re-opened), and
//!   the time a node stopped and started again during the flood takes to link.
//!
//! ```sh
//! cargo build --release --workspace --locked --all-targets
//! target/release/failoverbench --kills 10
//! ```

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow};
use clap::Parser;
use diffusion_estimator::Scenario;
use diffusion_harness::{ConnectionFlood, Harness, HarnessConfig, db, router_names, scheme_index};
use diffusion_node::Mode;

#[derive(Debug, Parser)]
#[command(about = "Router failover and connection floods on the secured paper network")]
struct Args {
    /// Router kills to time.
    #[arg(long, default_value_t = 10)]
    kills: usize,
    /// Paired flood runs (without, then with the flood).
    #[arg(long, default_value_t = 3)]
    repeat: usize,
    /// Seconds of each half of a flood pair.
    #[arg(long, default_value_t = 5.0)]
    flood_secs: f64,
    /// The nodes' pace (Hz).
    #[arg(long, default_value_t = 1000.0)]
    rate_hz: f64,
    /// The scheme (a label of paper-fig3).
    #[arg(long, default_value = "reduced-dim-r1")]
    scheme: String,
    /// Trial seed.
    #[arg(long, default_value_t = 3)]
    seed: u64,
}

const WAIT: Duration = Duration::from_secs(60);
const WINDOW: u64 = 200;
const SPAN: u64 = 2000;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => (v[n / 2 - 1] + v[n / 2]) / 2.0,
    }
}

/// The worst mean network MSD (dB) of a `WINDOW`-iteration window within `from..to`, from the
/// telemetry the observer received (iterations it did not receive are left out).
fn worst_window_db(h: &Harness, from: u64, to: u64) -> Option<f64> {
    let all: Vec<usize> = (0..h.nodes()).collect();
    let mut worst: Option<f64> = None;
    let mut start = from;
    while start + WINDOW <= to {
        if let Some(m) = h.mean_msd(&all, start..=start + WINDOW - 1) {
            let d = db(m);
            worst = Some(worst.map_or(d, |w: f64| w.max(d)));
        }
        start += WINDOW / 2;
    }
    worst
}

async fn routers_of(h: &Harness) -> Vec<Option<usize>> {
    let mut v = Vec::with_capacity(h.nodes());
    for k in 0..h.nodes() {
        v.push(h.router_of(k).await);
    }
    v
}

/// Waits until every node and the observer are linked through router `to`.
async fn wait_all_on(h: &Harness, to: usize, bound: Duration) -> Result<Duration> {
    let started = Instant::now();
    loop {
        if routers_of(h).await.iter().all(|r| *r == Some(to)) && h.observer_linked().await {
            return Ok(started.elapsed());
        }
        if started.elapsed() > bound {
            return Err(anyhow!("not every node on router {to} within {bound:?}"));
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
}

fn progress(h: &Harness) -> u64 {
    (0..h.nodes()).map(|k| h.iteration(k)).sum()
}

fn main() -> Result<()> {
    let args = Args::parse();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    rt.block_on(run(args))
}

async fn run(args: Args) -> Result<()> {
    let scenario = Arc::new(Scenario::paper_fig3());
    let certs = std::env::temp_dir().join(format!("failoverbench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&certs);
    let mut options = diffusion_security::CertOptions::new(scenario.nodes(), "failoverbench");
    options.routers = router_names(2);
    diffusion_security::generate(&certs, &options)?;
    let scheme = scheme_index(&scenario, &args.scheme)
        .with_context(|| format!("no scheme {} in paper-fig3", args.scheme))?;
    let mut config = HarnessConfig::new("failoverbench", scenario.clone(), scheme, args.seed);
    config.security = Some(certs.clone());
    config.routers = 2;
    config.mode = Mode::FreeRunning {
        rate_hz: Some(args.rate_hz),
    };
    config.history = 16_384;
    let mut h = Harness::start(config).await?;
    let n = h.nodes();
    h.wait_until(|h| (0..n).all(|k| h.iteration(k) >= SPAN + 500), WAIT)
        .await?;
    println!(
        "failoverbench: the secured paper network ({}, {} Hz), 2 routers, {} kills, {} flood pairs",
        args.scheme, args.rate_hz, args.kills, args.repeat
    );

    // failover
    let mut times = Vec::new();
    let mut excursions = Vec::new();
    for i in 0..args.kills {
        let on = routers_of(&h).await;
        let count = |r| on.iter().filter(|x| **x == Some(r)).count();
        let victim = if count(0) >= count(1) { 0 } else { 1 };
        let other = 1 - victim;
        let at = (0..n).map(|k| h.iteration(k)).max().unwrap_or(0);
        let before = worst_window_db(&h, at.saturating_sub(SPAN), at);
        h.kill_router(victim).await?;
        let took = wait_all_on(&h, other, Duration::from_secs(30)).await?;
        h.wait_until(|h| (0..n).all(|k| h.iteration(k) >= at + SPAN), WAIT)
            .await?;
        let during = worst_window_db(&h, at, at + SPAN);
        let moved = on.iter().filter(|x| **x == Some(victim)).count();
        match (before, during) {
            (Some(b), Some(d)) => {
                println!(
                    "  kill {}: router {} ({moved} nodes) stopped; all on router {} after {:.0} ms; worst window {:.2} dB (steady stretch before: {:.2} dB)",
                    i + 1,
                    ["a", "b"][victim],
                    ["a", "b"][other],
                    took.as_secs_f64() * 1e3,
                    d,
                    b
                );
                excursions.push(d - b);
            }
            _ => println!(
                "  kill {}: {:.0} ms; no MSD windows",
                i + 1,
                took.as_secs_f64() * 1e3
            ),
        }
        times.push(took.as_secs_f64() * 1e3);
        h.restart_router(victim).await?;
        tokio::time::sleep(Duration::from_secs(2)).await;
    }
    if !times.is_empty() {
        let max = times.iter().copied().fold(f64::MIN, f64::max);
        let worst = excursions.iter().copied().fold(f64::MIN, f64::max);
        println!(
            "failover: every node relinked after {:.0} ms median, {:.0} ms max ({} kills); MSD excursion (worst window after the kill minus worst window before) {:+.2} dB median, {:+.2} dB max",
            median(times.clone()),
            max,
            times.len(),
            median(excursions.clone()),
            worst
        );
    }

    // floods
    let targets: Vec<std::net::SocketAddr> = h
        .router_endpoints()
        .iter()
        .filter_map(|e| e.trim_start_matches("tls/").parse().ok())
        .collect();
    let half = Duration::from_secs_f64(args.flood_secs);
    let mut ratios = Vec::new();
    let mut links = Vec::new();
    for r in 0..args.repeat {
        let (t0, p0) = (Instant::now(), progress(&h));
        tokio::time::sleep(half).await;
        let quiet = (progress(&h) - p0) as f64 / t0.elapsed().as_secs_f64();
        let floods: Vec<ConnectionFlood> = targets
            .iter()
            .map(|t| {
                ConnectionFlood::start(*t, "127.0.0.2".parse().expect("an address"), 3000, 200)
            })
            .collect();
        tokio::time::sleep(Duration::from_secs(1)).await;
        let (t1, p1) = (Instant::now(), progress(&h));
        tokio::time::sleep(half).await;
        let flooded = (progress(&h) - p1) as f64 / t1.elapsed().as_secs_f64();
        let victim = r % n;
        h.kill(victim).await?;
        let started = Instant::now();
        h.restart(victim).await?;
        let linked = started.elapsed().as_secs_f64() * 1e3;
        let mut opened = 0;
        for f in floods {
            opened += f.stop().await.opened;
        }
        println!(
            "  flood {}: {:.0} node-iterations/s without, {:.0} with ({:.1} %); node {} restarted during it linked after {linked:.0} ms; the flood opened {opened} connections",
            r + 1,
            quiet,
            flooded,
            100.0 * flooded / quiet,
            victim + 1
        );
        ratios.push(flooded / quiet);
        links.push(linked);
        h.wait_until(|h| h.iteration(victim) >= 500, WAIT).await?;
    }
    if !ratios.is_empty() {
        println!(
            "flood: linked nodes keep {:.1} % of their rate (median of {} pairs, min {:.1} %); a node restarted during it links after {:.0} ms median, {:.0} ms max",
            100.0 * median(ratios.clone()),
            ratios.len(),
            100.0 * ratios.iter().copied().fold(f64::MAX, f64::min),
            median(links.clone()),
            links.iter().copied().fold(f64::MIN, f64::max)
        );
    }
    h.stop().await?;
    let _ = std::fs::remove_dir_all(&certs);
    Ok(())
}
