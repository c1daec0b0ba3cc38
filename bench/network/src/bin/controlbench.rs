//! `controlbench`: what the control plane costs, for the paper network (7 nodes), the
//! 100-node frontier network and `scenarios/rgg-1000.toml`.
//!
//! - **Config bytes**: the encoded `NetworkConfig` of version 1, as published on
//!   `diffusion/<network>/config` (and republished until acknowledged), beside the same
//!   message with the dense `N x N` matrix it carried before.
//! - **Validation time**: `diffusion_control::validate` (what a PATCH and every node run), for
//!   the scenario's own step sizes (decided by the per-node bound) and with node 1's step
//!   size above its own mean-square bound (the diagonal bound, then the exact check by
//!   doubling), median of `--repeat` runs; beside it, in the same run, what validation
//!   computed before (fixed-point iterations, capped at 2 000 000 steps or `--baseline-secs`;
//!   see [`before`]), as the baseline of the ratio.
//!
//! ```sh
//! cargo build --release --workspace --locked --bin controlbench
//! target/release/controlbench --repeat 5
//! ```

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Parser;
use diffusion_control::{Invalid, NetworkConfig, Versioned, validate};
use diffusion_estimator::Scenario;
use diffusion_estimator::stability::{StabilityError, per_node_bound};
use nalgebra::DMatrix;
use prost::Message;

#[derive(Debug, Parser)]
#[command(about = "Control-plane costs: config message bytes and validation time")]
struct Args {
    /// Runs per measurement (the median counts).
    #[arg(long, default_value_t = 5)]
    repeat: usize,
    /// The 1000-node scenario file.
    #[arg(long, default_value = "scenarios/rgg-1000.toml")]
    rgg_1000: String,
    /// Wall-clock cap of one baseline (fixed-point) run.
    #[arg(long, default_value_t = 20.0)]
    baseline_secs: f64,
}

fn main() -> Result<()> {
    let args = Args::parse();
    let networks = [
        ("paper (7)", Scenario::paper_fig3()),
        ("frontier-rgg (100)", Scenario::frontier_rgg()),
        (
            "rgg-1000 (1000)",
            Scenario::load(&args.rgg_1000).with_context(|| args.rgg_1000.clone())?,
        ),
    ];
    println!(
        "| network | config bytes (dense before) | case | validation | verdict | before | before / now |"
    );
    println!("|---|---:|---|---:|---|---:|---:|");
    for (name, scenario) in networks {
        let scenario = Arc::new(scenario);
        let scheme = scenario
            .schemes
            .iter()
            .position(|s| s.label == "full")
            .unwrap_or(0);
        let initial = diffusion_control::validate::initial(&scenario, scheme)
            .map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
        let message = diffusion_control::to_proto(&Versioned {
            version: 1,
            config: initial.clone(),
        });
        let bytes = message.encoded_len();
        // the dense N x N matrix in one packed repeated double, as field 7 carried it before
        let n = scenario.nodes();
        let dense = diffusion_proto::pb::NetworkConfig {
            self_weights: vec![0.5; n * n],
            link_weights: Vec::new(),
            symmetric: false,
            ..message
        }
        .encoded_len();
        let base = initial.config().clone();
        let bound = per_node_bound(&scenario.data);
        let mut above = base.clone();
        above.mu[0] = 1.5 * bound;
        for (case, config) in [
            ("scenario's mu".to_string(), base),
            (
                format!("node 1 at mu {:.2} (1.5x its bound)", 1.5 * bound),
                above,
            ),
        ] {
            let (time, verdict) = median(args.repeat, || {
                match validate::validate(config.clone(), &scenario) {
                    Ok(_) => "accepted".to_string(),
                    Err(e) => refusal(&e),
                }
            });
            let cap = Duration::from_secs_f64(args.baseline_secs);
            let (old, finished) = before(&scenario, &config, cap);
            let before_text = if finished {
                format!("{:.3} ms", old.as_secs_f64() * 1e3)
            } else {
                format!("> {:.0} s (capped)", old.as_secs_f64())
            };
            println!(
                "| {name} | {bytes} ({dense}) | {case} | {:.3} ms | {verdict} | {before_text} | {:.2} |",
                time.as_secs_f64() * 1e3,
                old.as_secs_f64() / time.as_secs_f64().max(1e-9)
            );
        }
    }
    Ok(())
}

/// What kind of refusal `e` is.
fn refusal(e: &Invalid) -> String {
    match e {
        Invalid::Stability(StabilityError::Undecided { .. }) => {
            "refused: undecided within the work bound".into()
        }
        Invalid::Stability(StabilityError::MeanSquareUnstable { .. }) => {
            "refused: mean-square unstable".into()
        }
        Invalid::Stability(StabilityError::Unstable { .. }) => "refused: mean unstable".into(),
        Invalid::Config(e) => format!("refused: {e}"),
        Invalid::Revoked(e) => format!("refused: {e}"),
    }
}

fn median(repeat: usize, mut f: impl FnMut() -> String) -> (Duration, String) {
    let mut times = Vec::new();
    let mut verdict = String::new();
    for _ in 0..repeat.max(1) {
        let t = Instant::now();
        verdict = f();
        times.push(t.elapsed());
    }
    times.sort();
    (times[times.len() / 2], verdict)
}

/// What validation computed before, in this run: the weights and the mean analysis (the
/// same as now), then the fixed-point iteration of the second-order recursion (dense, `O(N^3)`
/// per step, up to 2 000 000 steps) twice for the theory of `full` (with and without the
/// fourth-moment term, networks up to 200 nodes), and once more for the mean-square check when
/// a node is above its own bound (beyond 200 nodes such a configuration was refused at once);
/// `(time, finished within cap)`.
fn before(scenario: &Scenario, config: &NetworkConfig, cap: Duration) -> (Duration, bool) {
    let started = Instant::now();
    let Ok(weights) = diffusion_estimator::weights::CombinationWeights::new(
        &config.combination.rule(),
        &scenario.topology,
    ) else {
        return (started.elapsed(), false);
    };
    let spec = diffusion_estimator::network::SchemeSpec {
        label: config.scheme.to_string(),
        kind: config.scheme,
        mu: config.mu.clone(),
        sigma: config.sigma.clone(),
        projection_std: config.projection_std,
        resilience: Default::default(),
    };
    let _ = diffusion_estimator::analysis::analyze_mean(&weights, &scenario.data, &spec);
    let n = scenario.nodes();
    let bound = per_node_bound(&scenario.data);
    let mut runs = Vec::new();
    if n <= 200 {
        runs.extend([true, false]);
        if config.mu.iter().any(|&mu| mu >= bound) {
            runs.push(true);
        }
    }
    for fourth in runs {
        let left = cap.saturating_sub(started.elapsed());
        if !fixed_point(weights.matrix(), scenario, &config.mu, fourth, left) {
            return (started.elapsed(), false);
        }
    }
    (started.elapsed(), true)
}

/// One fixed-point run; `false` when stopped at `cap`.
fn fixed_point(
    lambda: &DMatrix<f64>,
    scenario: &Scenario,
    mu: &[f64],
    fourth: bool,
    cap: Duration,
) -> bool {
    let started = Instant::now();
    let n = lambda.nrows();
    let data = &scenario.data;
    let (m, r) = (data.dimension as f64, data.regressor_variance);
    let noise = data.mean_noise_variances(n);
    let b = DMatrix::from_fn(n, n, |i, k| lambda[(i, k)] * (1.0 - mu[k] * r));
    let (bt, lt) = (b.transpose(), lambda.transpose());
    let mut p = DMatrix::<f64>::zeros(n, n);
    let mut previous = f64::INFINITY;
    for _ in 0..2_000_000 {
        if started.elapsed() > cap {
            return false;
        }
        let diag: Vec<f64> = (0..n)
            .map(|k| {
                let q = if fourth {
                    r * (m + 1.0) * p[(k, k)]
                } else {
                    0.0
                };
                mu[k] * mu[k] * r * (noise[k] + q)
            })
            .collect();
        let inner = DMatrix::from_fn(n, n, |i, k| lambda[(i, k)] * diag[k]);
        p = &b * &p * &bt + inner * &lt;
        let trace = p.trace();
        if !trace.is_finite() || trace > 1e12 || (trace - previous).abs() <= 1e-15 * trace {
            return true;
        }
        previous = trace;
    }
    true
}
