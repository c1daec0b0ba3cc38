//! `netbench`: networked benchmarks of diffusion-net, all measured in one process and one run
//! (this machine is shared and its speed drifts, so every figure that is compared is measured
//! beside its baseline):
//!
//! 1. lockstep rounds per second of the paper's 7-node network, one zenoh session per node on
//!    loopback TCP (a clique, multicast off), each node running `diffusion_node::run_node`.
//!    The rounds are timed from the inside by a subscriber to the nodes' telemetry (published
//!    after every round): from every node past round 1 to every node past the last round, so
//!    the startup (each node waits for its neighbours' liveliness) and the final linger are
//!    left out. Cross-check from the outside: every scheme runs `N` and `2N` rounds and
//!    `N / (wall(2N) - wall(N))` cancels the startup (of the least disturbed runs: the
//!    difference of one repeat's two walls is too noisy on its own);
//! 2. zenoh's own round trip on the same setup (sequential ping-pong, small payload), the
//!    baseline of the ratio `lockstep rounds/s ÷ ping-pong round trips/s`;
//! 3. encoded bytes per update of every scheme of paper-fig3 and paper-fig4, on real payloads
//!    of `NodeCore` at real seq values, with and without the periodic keyframes.
//!
//! 4. with `--tls`, the price of transport security: every scheme in lockstep over a router
//!    with the nodes its clients, plaintext TCP against what a secured deployment runs (mutual
//!    TLS with each node's certificate, the router enforcing the network's ACL), paired in
//!    each repeat (the order alternates), `TLS rounds/s ÷ plaintext rounds/s`.
//!
//! Each of the `R` repeats measures the ping-pong and then every scheme, so the figures of one
//! repeat are paired; the summary gives the best of the `R` repeats (the fastest, the least
//! disturbed by the machine) and their ratio, and the median over the repeats of the paired
//! ratios.

mod args;
mod bytes;
mod json;
mod lockstep;
mod measure;
mod net;
mod pingpong;
mod report;
mod routed;
mod stats;
mod tls_report;

use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{Context, Result, bail};
use clap::Parser;
use diffusion_estimator::Scenario;

use crate::args::{Args, Sessions};

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> ExitCode {
    let args = Args::parse();
    let fig3 = Arc::new(Scenario::paper_fig3());
    // bad input exits with 2, like the other binaries of the project
    let schemes = match resolve(&fig3, &args.schemes) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::from(2);
        }
    };
    match run(args, fig3, schemes).await {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// The indices of the schemes labelled `labels` in `scenario`.
fn resolve(scenario: &Scenario, labels: &[String]) -> Result<Vec<usize>> {
    labels
        .iter()
        .map(|label| {
            let Some(i) = scenario.schemes.iter().position(|s| &s.label == label) else {
                bail!(
                    "unknown scheme {label:?} (paper-fig3 has {})",
                    scenario.labels().join(", ")
                );
            };
            Ok(i)
        })
        .collect()
}

async fn run(args: Args, fig3: Arc<Scenario>, schemes: Vec<usize>) -> Result<()> {
    let fig4 = Scenario::paper_fig4();

    // 3. bytes: no network, deterministic, done first
    let mut rows = Vec::new();
    let mut seen = Vec::new();
    for scenario in [&*fig3, &fig4] {
        for (i, s) in scenario.schemes.iter().enumerate() {
            if seen.contains(&s.label) {
                continue;
            }
            seen.push(s.label.clone());
            rows.push(
                bytes::measure(
                    scenario,
                    i,
                    args.seed,
                    args.bytes_iterations,
                    args.keyframe_every,
                )
                .with_context(|| format!("bytes of {}", s.label))?,
            );
        }
    }
    // the order of docs/algorithms.md's table: full, reduced-dim r = 1.., single-bit, then nothing sent
    let rank = |label: &str| {
        [
            "full",
            "reduced-dim",
            "single-bit-sign",
            "single-bit-projection",
        ]
        .iter()
        .position(|p| label.starts_with(p))
        .unwrap_or(4)
    };
    rows.sort_by_key(|r| (rank(&r.label), r.payload_bits));

    // 1 and 2: the network
    let n = fig3.nodes();
    eprintln!("netbench: opening {n} + 2 zenoh sessions on loopback");
    let sessions = net::clique(n).await?;
    let pair_sessions = match net::clique(2).await {
        Ok(s) => s,
        Err(e) => {
            net::close_all(sessions).await;
            return Err(e);
        }
    };
    let certs = if args.tls {
        let dir = std::env::temp_dir().join(format!("netbench-certs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        diffusion_security::generate(&dir, &diffusion_security::CertOptions::new(n, "netbench"))
            .context("generating the benchmark's certificates")?;
        Some(dir)
    } else {
        None
    };
    // shared: every node on the first session of the clique (the others idle)
    let node_sessions = match args.sessions {
        Sessions::PerNode => sessions.clone(),
        Sessions::Shared => vec![sessions[0].clone(); n],
    };
    let measured = measure::measure(
        &args,
        &fig3,
        &schemes,
        &node_sessions,
        &pair_sessions,
        certs.as_deref(),
    )
    .await;
    if let Some(dir) = &certs {
        let _ = std::fs::remove_dir_all(dir);
    }
    net::close_all(sessions).await;
    net::close_all(pair_sessions).await;
    let repeats = measured?;

    let report = report::report(&args, &fig3, &schemes, &repeats, &rows);
    if let Some(path) = &args.json {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        std::fs::write(path, serde_json::to_string_pretty(&report)? + "\n")
            .with_context(|| format!("writing {}", path.display()))?;
        eprintln!("netbench: wrote {}", path.display());
    }
    Ok(())
}
