//! The wire budget at the defaults of a deployment (`diffusion run --scenario frontier`): the
//! paper network free-running at 1000 Hz, keyframes every 100 updates, telemetry at the
//! default 2 reports per second, and the control service (its configuration and the nodes'
//! acks on the same keys). An outside subscriber to `diffusion/<network>/**` counts every
//! message payload byte of each node ([`diffusion_harness::wire`]):
//!
//! - `adaptive-single-bit` (1 payload bit per iteration): at most 16 bytes per node-iteration
//!   in total, updates, keyframes, telemetry and acks;
//! - `batched-single-bit-x16` (16 bits every 16th iteration): at most 4;
//! - each node's own account of what it published (its telemetry's byte totals, which the run
//!   summary, the node report and `/metrics` give) agrees with what the subscriber received,
//!   within 2 %;
//! - and the observer still has the MSD of every iteration of every node (the telemetry
//!   carries a trace of the iterations since the previous report, in 0.05 dB steps), the
//!   report's own iteration exactly.

use std::sync::Arc;
use std::time::Duration;

use diffusion_estimator::Scenario;
use diffusion_harness::wire::WireCounter;
use diffusion_harness::{ApiOptions, Harness, HarnessConfig, one_at_a_time, scheme_index};
use diffusion_node::Mode;
use diffusion_proto::telemetry::DEFAULT_TELEMETRY_HZ;

const WAIT: Duration = Duration::from_secs(60);

/// How long the subscriber counts (at 1000 Hz: about 4000 iterations per node, 8 reports).
const COUNT_FOR: Duration = Duration::from_secs(4);

async fn measure(label: &str, budget: f64) {
    let scenario = Arc::new(Scenario::frontier());
    let scheme = scheme_index(&scenario, label).expect("the frontier scenario has it");
    let mut config = HarnessConfig::new(format!("wire-{label}"), scenario, scheme, 5);
    config.mode = Mode::FreeRunning {
        rate_hz: Some(1000.0),
    };
    // the deployment's default, not the harness's faster one
    config.telemetry_hz = DEFAULT_TELEMETRY_HZ;
    config.control = Some(ApiOptions::default());
    let h = Harness::start(config).await.expect("harness starts");
    let n = h.nodes();
    let counter = WireCounter::declare(h.observer().expect("observer"), h.keys(), n)
        .await
        .expect("subscriber");
    tokio::time::sleep(COUNT_FOR).await;
    let nodes = counter.nodes();
    let history: Vec<Vec<(u64, f64)>> = (0..n).map(|k| h.history(k)).collect();
    let latest: Vec<_> = (0..n).map(|k| h.telemetry(k)).collect();
    h.stop().await.expect("clean stop");

    assert_eq!(nodes.len(), n, "every node reported twice: {nodes:?}");
    for w in &nodes {
        let total = w.total_per_iteration();
        eprintln!(
            "{label} node {}: {:.2} bytes per iteration over {} iterations (updates {:.2}, of which keyframes {:.2}; telemetry {:.2}; acks {:.3}; other {:.3}); the node's own count {:.2}",
            w.id,
            total,
            w.iterations,
            w.per_iteration(w.bytes.updates),
            w.per_iteration(w.bytes.keyframes),
            w.per_iteration(w.bytes.telemetry),
            w.per_iteration(w.bytes.acks),
            w.per_iteration(w.bytes.other),
            w.per_iteration(w.reported),
        );
        assert!(w.iterations >= 1000, "node {}: {w:?}", w.id);
        assert!(
            total <= budget,
            "{label} node {}: {total:.2} bytes per iteration, over the budget of {budget}",
            w.id
        );
        assert!(w.bytes.keyframes > 0, "keyframes are part of the count");
        let own = w.per_iteration(w.reported);
        assert!(
            (own - total).abs() <= 0.02 * total,
            "node {}: reports {own:.3} bytes per iteration, the subscriber received {total:.3}",
            w.id
        );
    }
    // full resolution: every iteration of the counted window, once, in order
    for (k, points) in history.iter().enumerate() {
        let seqs: Vec<u64> = points.iter().map(|p| p.0).collect();
        assert!(seqs.len() >= 3000, "node {}: {} points", k + 1, seqs.len());
        assert!(
            seqs.windows(2).all(|w| w[1] == w[0] + 1),
            "node {}: the MSD trace skips iterations",
            k + 1
        );
        let t = latest[k].as_ref().expect("a report");
        if let (Some(msd), Some(&(seq, value))) = (t.msd, points.last())
            && seq == t.seq
        {
            assert_eq!(value, msd, "the report's own iteration is exact");
        }
        assert!(
            points.iter().all(|p| p.1.is_finite() && p.1 > 0.0),
            "node {}",
            k + 1
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn adaptive_single_bit_publishes_at_most_16_bytes_per_iteration() {
    let _serial = one_at_a_time().await;
    tokio::time::timeout(WAIT, measure("adaptive-single-bit", 16.0))
        .await
        .expect("within the wait");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn batched_single_bit_x16_publishes_at_most_4_bytes_per_iteration() {
    let _serial = one_at_a_time().await;
    tokio::time::timeout(WAIT, measure("batched-single-bit-x16", 4.0))
        .await
        .expect("within the wait");
}
