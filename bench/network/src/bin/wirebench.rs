//! `wirebench`: every byte a node publishes per iteration, per scheme, as an outside
//! subscriber to `diffusion/<network>/**` counts it ([`diffusion_harness::wire`]).
//!
//! The paper network of the `frontier` scenario runs in-process at the deployment's defaults
//! (free-running at 1000 Hz, keyframes every 100 updates, the control service on, telemetry at
//! 2 reports per second) for `--seconds` per scheme; beside it, in the same run, the same
//! scheme with telemetry at 1000 reports per second, one per iteration as nodes published it
//! before telemetry had its own rate: the baseline of the ratio. Each figure is the mean over
//! the 7 nodes of their bytes between their first and last report heard.
//!
//! ```sh
//! cargo build --release --workspace --locked --bin wirebench
//! target/release/wirebench --seconds 4
//! ```

use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result, anyhow};
use clap::Parser;
use diffusion_estimator::Scenario;
use diffusion_harness::wire::{NodeWire, WireCounter};
use diffusion_harness::{ApiOptions, Harness, HarnessConfig};
use diffusion_node::Mode;
use diffusion_proto::telemetry::{DEFAULT_TELEMETRY_HZ, TELEMETRY_HZ_RANGE};

#[derive(Debug, Parser)]
#[command(about = "Bytes a node publishes per iteration, per scheme, counted by a subscriber")]
struct Args {
    /// How long each run is counted, in seconds.
    #[arg(long, default_value_t = 4.0)]
    seconds: f64,
    /// Schemes of the frontier scenario (labels, comma-separated; default: all).
    #[arg(long, value_delimiter = ',')]
    schemes: Vec<String>,
}

/// Means over the nodes, bytes per node-iteration.
struct Figures {
    total: f64,
    updates: f64,
    keyframes: f64,
    telemetry: f64,
    acks: f64,
    reported: f64,
}

fn mean(nodes: &[NodeWire], f: impl Fn(&NodeWire) -> f64) -> f64 {
    nodes.iter().map(f).sum::<f64>() / nodes.len().max(1) as f64
}

async fn measure(
    scenario: &Arc<Scenario>,
    scheme: usize,
    telemetry_hz: f64,
    seconds: f64,
    run: usize,
) -> Result<Figures> {
    let label = &scenario.schemes[scheme].label;
    let mut config = HarnessConfig::new(format!("wirebench-{run}"), scenario.clone(), scheme, 5);
    config.mode = Mode::FreeRunning {
        rate_hz: Some(1000.0),
    };
    config.telemetry_hz = telemetry_hz;
    config.control = Some(ApiOptions::default());
    let h = Harness::start(config)
        .await
        .map_err(|e| anyhow!("{label}: {e}"))?;
    let observer = h.observer().context("the harness's observer")?;
    let counter = WireCounter::declare(observer, h.keys(), h.nodes())
        .await
        .map_err(|e| anyhow!("{label}: {e}"))?;
    tokio::time::sleep(Duration::from_secs_f64(seconds)).await;
    let nodes = counter.nodes();
    h.stop().await.map_err(|e| anyhow!("{label}: {e}"))?;
    if nodes.len() != scenario.nodes() {
        return Err(anyhow!(
            "{label}: {} of {} nodes reported twice",
            nodes.len(),
            scenario.nodes()
        ));
    }
    Ok(Figures {
        total: mean(&nodes, NodeWire::total_per_iteration),
        updates: mean(&nodes, |w| w.per_iteration(w.bytes.updates)),
        keyframes: mean(&nodes, |w| w.per_iteration(w.bytes.keyframes)),
        telemetry: mean(&nodes, |w| w.per_iteration(w.bytes.telemetry)),
        acks: mean(&nodes, |w| w.per_iteration(w.bytes.acks)),
        reported: mean(&nodes, |w| w.per_iteration(w.reported)),
    })
}

fn main() -> Result<()> {
    let args = Args::parse();
    let scenario = Arc::new(Scenario::frontier());
    let schemes: Vec<usize> = if args.schemes.is_empty() {
        (0..scenario.schemes.len()).collect()
    } else {
        args.schemes
            .iter()
            .map(|l| {
                scenario
                    .schemes
                    .iter()
                    .position(|s| &s.label == l)
                    .with_context(|| format!("the frontier scenario has no scheme {l}"))
            })
            .collect::<Result<_>>()?
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    println!(
        "| scheme | payload bits | bytes published per node-iteration | updates | keyframes | telemetry | acks | node's own count | telemetry every iteration (before) | before / now |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for (run, &scheme) in schemes.iter().enumerate() {
        let spec = &scenario.schemes[scheme];
        let now = rt.block_on(measure(
            &scenario,
            scheme,
            DEFAULT_TELEMETRY_HZ,
            args.seconds,
            2 * run,
        ))?;
        let before = rt.block_on(measure(
            &scenario,
            scheme,
            *TELEMETRY_HZ_RANGE.end(),
            args.seconds,
            2 * run + 1,
        ))?;
        println!(
            "| {} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.3} | {:.2} | {:.2} | {:.1} |",
            spec.label,
            spec.kind.payload_bits(scenario.dimension()),
            now.total,
            now.updates,
            now.keyframes,
            now.telemetry,
            now.acks,
            now.reported,
            before.total,
            before.total / now.total,
        );
    }
    Ok(())
}
