//! The frontier schemes on a live network, switched through the control API: the 7-node paper
//! network free-running over zenoh goes `full` → `adaptive-single-bit` →
//! `quantized-differential` (bits 2) → `partial-diffusion` (coords 1) → `batched-single-bit`
//! (batch 4), one PATCH each. After each switch, from the telemetry:
//!
//! - every node acknowledged the version and its updates carry it;
//! - the payload bits per node-iteration are the scheme's: 1, `m * bits` = 12, one double = 64,
//!   and for the batched scheme 4 bits every 4th iteration (exactly `4 * (#multiples of 4)` in
//!   a window, so 1 on average), and the update messages one per iteration, or one per batch
//!   (nothing is published between batches);
//! - the network MSD stays finite and bounded: below -5 dB in every window of each phase,
//!   below -12 dB in its second half (it stays near the level `full` reached; see the
//!   constants);
//! - no update was rejected (every replica decoded every update of the scheme its sender
//!   switched to), and each node's replica of each neighbour equals that neighbour's snapshot
//!   at the same seq (the inspection shows a replica's estimate `a`; the snapshot, which a
//!   resync installs, is the scheme's whole decoder state: `a`, then the adaptive steps and
//!   last bits, and is checked to have that length).

use std::sync::Arc;
use std::time::Duration;

use diffusion_estimator::Scenario;
use diffusion_estimator::scheme::SchemeKind;
use diffusion_harness::{
    ApiOptions, Harness, HarnessConfig, Method, StatusCode, db, one_at_a_time, scheme_index,
};
use diffusion_node::Mode;
use serde_json::{Value, json};

/// Nodes iterate at 1000 Hz.
const RATE_HZ: f64 = 1000.0;

/// Waits on the network are generous: CI machines are slow and loaded.
const WAIT: Duration = Duration::from_secs(60);

/// Iterations each scheme runs for before the next switch.
const PHASE: u64 = 1500;

/// MSD windows of each phase (iterations), and the bounds: every window (through the switch)
/// below `BOUNDED_BELOW_DB`, the second half of the phase below `SETTLED_BELOW_DB`. Measured
/// (seed 11, 250-iteration windows): -17.4 dB under `full`, then -17 to -19 dB in every
/// window of every frontier scheme, with no visible transient at the switches; a window
/// fluctuates by about 1 dB. A diverging scheme, or replicas drifting from their senders, is
/// far above -12 dB within a few hundred iterations.
const WINDOW: u64 = 250;
const BOUNDED_BELOW_DB: f64 = -5.0;
const SETTLED_BELOW_DB: f64 = -12.0;

async fn start(network: &str) -> Harness {
    let scenario = Arc::new(Scenario::paper_fig3());
    let full = scheme_index(&scenario, "full").expect("paper-fig3 has full");
    let mut config = HarnessConfig::new(network, scenario, full, 11);
    config.mode = Mode::FreeRunning {
        rate_hz: Some(RATE_HZ),
    };
    config.control = Some(ApiOptions::default());
    Harness::start(config).await.expect("harness starts")
}

/// Per node: `(seq, payload_bits_sent, updates_sent)` of its latest telemetry.
fn bits(h: &Harness) -> Vec<(u64, u64, u64)> {
    h.latest()
        .into_iter()
        .map(|t| t.map_or((0, 0, 0), |t| (t.seq, t.payload_bits_sent, t.updates_sent)))
        .collect()
}

/// Per node: `(updates_rejected, updates_dropped, resyncs)` of its latest telemetry.
fn trouble(h: &Harness) -> Vec<(u64, u64, u64)> {
    h.latest()
        .into_iter()
        .map(|t| {
            t.map_or((u64::MAX, 0, 0), |t| {
                (t.updates_rejected, t.updates_dropped, t.resyncs)
            })
        })
        .collect()
}

async fn wait_past(h: &Harness, seq: u64) {
    h.wait_until(|h| (0..h.nodes()).all(|k| h.iteration(k) > seq), WAIT)
        .await
        .unwrap_or_else(|_| panic!("every node passes iteration {seq}"));
}

fn max_iteration(h: &Harness) -> u64 {
    (0..h.nodes()).map(|k| h.iteration(k)).max().unwrap_or(0)
}

struct Phase {
    kind: SchemeKind,
    scheme: Value,
    /// Payload bits a node sends per iteration (on average, for the batched scheme).
    bits: u64,
    /// `batched-single-bit`: the batch size.
    batch: Option<u64>,
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn frontier_schemes_switch_on_a_live_network() {
    let _serial = one_at_a_time().await;
    let h = start("control-frontier").await;
    let nodes: Vec<usize> = (0..h.nodes()).collect();
    h.wait_until(|h| h.network_msd_db().is_some_and(|d| d < -12.0), WAIT)
        .await
        .expect("full converges");
    let t = max_iteration(&h);
    wait_past(&h, t + 300).await;
    let full_db = db(h.mean_msd(&nodes, t + 1..=t + 300).expect("telemetry"));
    eprintln!("full: {full_db:.2} dB");

    let phases = [
        Phase {
            kind: SchemeKind::AdaptiveSingleBit,
            scheme: json!({"name": "adaptive-single-bit"}),
            bits: 1,
            batch: None,
        },
        Phase {
            kind: SchemeKind::QuantizedDifferential { bits: 2 },
            scheme: json!({"name": "quantized-differential", "bits": 2}),
            bits: 12,
            batch: None,
        },
        Phase {
            kind: SchemeKind::PartialDiffusion { coords: 1 },
            scheme: json!({"name": "partial-diffusion", "coords": 1}),
            bits: 64,
            batch: None,
        },
        Phase {
            kind: SchemeKind::BatchedSingleBit { batch: 4 },
            scheme: json!({"name": "batched-single-bit", "batch": 4}),
            bits: 1,
            batch: Some(4),
        },
    ];
    let mut summary = Vec::new();
    for (i, phase) in phases.iter().enumerate() {
        let version = i as u64 + 1;
        let name = phase.scheme["name"].as_str().unwrap_or("?").to_string();
        let r = h
            .api(
                Method::PATCH,
                "/v1/network",
                Some(json!({ "scheme": phase.scheme })),
                &[],
            )
            .await
            .expect("the router answers");
        assert_eq!(r.status, StatusCode::OK, "{name}: {}", r.text);
        assert_eq!(r.body["version"], version);
        assert_eq!(r.body["outcome"]["applied"], json!([1, 2, 3, 4, 5, 6, 7]));
        assert_eq!(r.body["network"]["scheme"], phase.scheme);
        assert_eq!(
            r.body["network"]["payload_bits_per_node_iteration"],
            phase.bits
        );
        let switched = max_iteration(&h);
        // every node acknowledged it, and its telemetry names it
        let control = h.control_nodes().expect("control");
        for k in 1..=7 {
            assert_eq!(control.acked(k), Some(version), "{name}: node {k}");
        }
        h.wait_until(
            |h| {
                h.latest()
                    .iter()
                    .all(|t| t.as_ref().is_some_and(|t| t.config_version == version))
            },
            WAIT,
        )
        .await
        .unwrap_or_else(|_| panic!("{name}: every node runs version {version}"));

        // payload bits, away from the switch (the first batch may be short)
        wait_past(&h, switched + 200).await;
        let a = bits(&h);
        wait_past(&h, switched + 1200).await;
        let b = bits(&h);
        let per_iteration: Vec<f64> = a
            .iter()
            .zip(&b)
            .map(|(a, b)| (b.1 - a.1) as f64 / (b.0 - a.0) as f64)
            .collect();
        // update messages: one per iteration, one per batch for the batched scheme
        for (k, (a, b)) in a.iter().zip(&b).enumerate() {
            assert_eq!(
                b.2 - a.2,
                phase.kind.sends_in(a.0 + 1, b.0),
                "{name}: node {} published {} updates over iterations {}..={}",
                k + 1,
                b.2 - a.2,
                a.0 + 1,
                b.0
            );
        }
        match phase.batch {
            None => assert!(
                per_iteration.iter().all(|&x| x == phase.bits as f64),
                "{name} sends {} bits per node-iteration: {per_iteration:?}",
                phase.bits
            ),
            Some(batch) => {
                for (k, (a, b)) in a.iter().zip(&b).enumerate() {
                    // a batch of `batch` bits at every iteration that is a multiple of it: over
                    // the whole batches between the two readings, exactly 1 bit per iteration
                    let whole = batch * (b.0 / batch - a.0 / batch);
                    assert_eq!(
                        b.1 - a.1,
                        whole,
                        "{name}: node {} sent {} bits over iterations {}..={} ({whole} expected)",
                        k + 1,
                        b.1 - a.1,
                        a.0 + 1,
                        b.0
                    );
                    assert!(
                        ((b.1 - a.1) as f64 / (b.0 - a.0) as f64 - 1.0).abs()
                            <= batch as f64 / (b.0 - a.0) as f64,
                        "{name}: {per_iteration:?}"
                    );
                }
            }
        }

        // the MSD through the phase
        wait_past(&h, switched + PHASE).await;
        let windows: Vec<f64> = (0..PHASE / WINDOW)
            .map(|w| {
                let from = switched + 1 + WINDOW * w;
                db(h.mean_msd(&nodes, from..=from + WINDOW - 1)
                    .expect("telemetry"))
            })
            .collect();
        eprintln!(
            "{name}: {per_iteration:?} bits per node-iteration; MSD per {WINDOW} iterations {windows:.2?} dB"
        );
        assert!(
            windows
                .iter()
                .all(|w| w.is_finite() && *w < BOUNDED_BELOW_DB),
            "{name}: bounded below {BOUNDED_BELOW_DB} dB: {windows:.2?}"
        );
        let settled = &windows[windows.len() / 2..];
        assert!(
            settled.iter().all(|w| *w < SETTLED_BELOW_DB),
            "{name}: below {SETTLED_BELOW_DB} dB after {} iterations: {windows:.2?}",
            WINDOW * (windows.len() / 2) as u64
        );
        // no update refused (a loaded machine may drop one on the way: zenoh's congestion
        // control; that costs a resync, which must then leave the replicas equal, below)
        let trouble = trouble(&h);
        assert!(
            trouble.iter().all(|&(rejected, _, _)| rejected == 0),
            "{name}: (rejected, dropped, resyncs) per node: {trouble:?}"
        );
        if trouble
            .iter()
            .any(|&(_, dropped, resyncs)| dropped + resyncs > 0)
        {
            eprintln!("{name}: (rejected, dropped, resyncs) per node: {trouble:?}");
        }
        // every replica is the whole state (a, and the adaptive steps and last bits) ...
        let state_len = phase.kind.state_len(h.config().scenario.dimension());
        for &k in &nodes {
            let inspection = h
                .inspect(k, Duration::from_secs(2))
                .await
                .expect("the node answers");
            for r in &inspection.replicas {
                assert_eq!(
                    r.replica.len(),
                    state_len,
                    "{name}: node {}'s replica of node {} is the whole state",
                    k + 1,
                    r.neighbour + 1
                );
            }
        }
        // ... and equals its sender's snapshot at the same seq
        let checks = h
            .wait_replicas_agree(&nodes, Duration::from_secs(10))
            .await
            .expect("inspections answer");
        assert!(checks.iter().all(|c| c.agrees()), "{name}: {checks:?}");
        summary.push((name, per_iteration[0], *windows.last().expect("windows")));
    }
    eprintln!("full {full_db:.2} dB; then (scheme, bits, last MSD window dB): {summary:.2?}");

    let reports = h.stop().await.expect("clean stop");
    assert_eq!(reports.len(), 7);
    for r in &reports {
        assert_eq!(r.config_version, 4, "node {}", r.index + 1);
        assert_eq!(r.bad_configs, 0, "node {}", r.index + 1);
        assert_eq!(r.malformed, 0, "node {}", r.index + 1);
        assert_eq!(r.counters.updates_rejected, 0, "node {}", r.index + 1);
        assert!(r.msd.is_some_and(f64::is_finite), "node {}", r.index + 1);
    }
}
