//! Watches a running network for a while and reports what the dashboard did:
//!
//! ```text
//! diffusion run --no-api &                     # the paper network on tcp/127.0.0.1:7447
//! cargo run --release -p diffusion-dashboard --example watch -- \
//!     tcp/127.0.0.1:7447 10 run.rrd            # 10 s into run.rrd (or `serve`, `spawn`, `auto`)
//! python3 dashboard/check_rrd.py run.rrd --nodes 7
//! ```
//!
//! Arguments: the zenoh endpoint to connect to, seconds to watch, the sink (`auto`, `spawn`,
//! `serve`, or an `.rrd` path), and optionally the network name (`paper`).

use std::sync::Arc;
use std::time::{Duration, Instant};

use diffusion_dashboard::{Dashboard, DashboardSpec, Sink};
use diffusion_estimator::Scenario;
use tokio_util::sync::CancellationToken;

#[tokio::main(flavor = "multi_thread")]
async fn main() -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let endpoint = args.first().map_or("tcp/127.0.0.1:7447", String::as_str);
    let secs: f64 = args.get(1).map_or(Ok(10.0), |s| s.parse())?;
    let sink = match args.get(2).map_or("auto", String::as_str) {
        "auto" => Sink::Auto,
        "spawn" => Sink::Spawn,
        "serve" => Sink::Serve {
            web_port: 0,
            grpc_port: 0,
        },
        path => Sink::Rrd(path.into()),
    };
    let network = args.get(3).map_or("paper", String::as_str);
    let mut config = zenoh::Config::default();
    config.insert_json5("mode", r#""client""#)?;
    config.insert_json5("scouting/multicast/enabled", "false")?;
    config.insert_json5("connect/endpoints", &format!(r#"["{endpoint}"]"#))?;
    let session = zenoh::open(config).await?;
    let spec = DashboardSpec::new(network, Arc::new(Scenario::paper_fig3()), sink);
    let dashboard = Dashboard::start(&session, spec, CancellationToken::new()).await?;
    if let Some(url) = dashboard.url() {
        println!("open {url}");
    }
    let started = Instant::now();
    while started.elapsed().as_secs_f64() < secs {
        tokio::time::sleep(Duration::from_secs(1)).await;
        let s = dashboard.stats();
        println!(
            "{:>5.1} s: {} received, {} logged, {} decimated, {} malformed, network iteration {:?}",
            started.elapsed().as_secs_f64(),
            s.received,
            s.logged,
            s.decimated,
            s.malformed,
            s.last_iteration
        );
    }
    let elapsed = started.elapsed().as_secs_f64();
    let report = dashboard.finish().await?;
    let s = report.stats;
    println!(
        "{:.0} messages/s received over {elapsed:.1} s; {} logged, {} decimated, {} malformed; {} network points up to iteration {:?}; {} config versions",
        s.received as f64 / elapsed,
        s.logged,
        s.decimated,
        s.malformed,
        s.network_points,
        s.last_iteration,
        s.config_versions
    );
    session.close().await?;
    Ok(())
}
