//! A flood from an unauthenticated source on a plaintext network: 10 000 messages a second on
//! `node/*/update` for 15 s (bytes that are not protobuf, and well-formed updates naming
//! another sender than their key's), published by a session that is not a node. Every node
//! stays connected, the log grows by a few lines a second (refusals are rate-limited: one
//! line per neighbour and kind every 10 s), and the network MSD over the flood stays within
//! 1 dB of the simulator's trial of the same seed.
//!
//! Its own test binary: it installs a process-wide tracing subscriber that counts warnings.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use diffusion_estimator::Scenario;
use diffusion_estimator::scheme::Payload;
use diffusion_harness::{Harness, HarnessConfig, db, scheme_index, simulated_mean_msd};
use diffusion_proto::WireUpdate;
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::layer::{Context, Layer, SubscriberExt};

/// Counts every event at WARN or ERROR, whoever logs it (the nodes, zenoh).
struct CountWarnings(Arc<AtomicU64>);

impl<S: Subscriber> Layer<S> for CountWarnings {
    fn on_event(&self, event: &Event<'_>, _ctx: Context<'_, S>) {
        if *event.metadata().level() <= Level::WARN {
            self.0.fetch_add(1, Ordering::Relaxed);
        }
    }
}

const RATE_PER_SEC: u64 = 10_000;
const FLOOD: Duration = Duration::from_secs(15);

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flood_of_garbage_changes_nothing() {
    let warnings = Arc::new(AtomicU64::new(0));
    tracing::subscriber::set_global_default(
        tracing_subscriber::registry().with(CountWarnings(warnings.clone())),
    )
    .expect("the only subscriber of this binary");
    let scenario = Arc::new(Scenario::paper_fig3());
    let scheme = scheme_index(&scenario, "reduced-dim-r1").expect("a scheme of paper-fig3");
    let seed = 31;
    let mut config = HarnessConfig::new("flood", scenario.clone(), scheme, seed);
    config.history = 32_768;
    let h = Harness::start(config).await.expect("harness starts");
    let n = h.nodes();
    let all: Vec<usize> = (0..n).collect();
    h.wait_until(|h| all.iter().all(|&k| h.iteration(k) >= 500), FLOOD)
        .await
        .expect("runs");

    let observer = h.observer().expect("observer").clone();
    let keys: Vec<String> = (1..=n).map(|k| h.keys().update(k)).collect();
    let before = warnings.load(Ordering::Relaxed);
    let from = all.iter().map(|&k| h.iteration(k)).max().unwrap_or(0) + 200;
    let started = Instant::now();
    let flood = tokio::spawn(async move {
        let mut tick = tokio::time::interval(Duration::from_millis(10));
        let per_tick = RATE_PER_SEC / 100;
        let mut sent = 0u64;
        while started.elapsed() < FLOOD {
            tick.tick().await;
            for i in 0..per_tick {
                let k = ((sent + i) % keys.len() as u64) as usize;
                let bytes = if i % 2 == 0 {
                    vec![0xff, (sent % 251) as u8, 0x13, 0x00, 0xff]
                } else {
                    // well formed, but naming the next node as sender
                    WireUpdate {
                        sender: ((k + 1) % keys.len() + 1) as u32,
                        seq: sent + 1,
                        config_version: 0,
                        payload: Payload::Projected(vec![0.5]),
                        keyframe: None,
                    }
                    .encode_to_vec()
                };
                observer.put(&keys[k], bytes).await.expect("put");
            }
            sent += per_tick;
        }
        sent
    });
    let sent = flood.await.expect("flood");
    let elapsed = started.elapsed().as_secs_f64();
    let during = warnings.load(Ordering::Relaxed) - before;
    let to = all.iter().map(|&k| h.iteration(k)).min().unwrap_or(0);
    assert!(to > from + 5000, "the nodes kept iterating: {from}..{to}");
    let alive = h.alive();
    let flooded = db(h.mean_msd(&all, from..=to).expect("telemetry"));
    let simulated = db(simulated_mean_msd(&scenario, scheme, seed, 1, from..=to).expect("sim"));
    eprintln!(
        "flood: {sent} messages in {elapsed:.1} s ({:.0}/s); {during} warning lines ({:.1}/s); network MSD {flooded:.2} dB over {from}..={to}, simulator {simulated:.2} dB",
        sent as f64 / elapsed,
        during as f64 / elapsed,
    );
    assert!(
        sent as f64 / elapsed > 0.8 * RATE_PER_SEC as f64,
        "the flood was too slow"
    );
    assert!(
        alive.iter().all(|&a| a),
        "every node stays connected: {alive:?}"
    );
    assert!(
        (during as f64) < 6.0 * elapsed,
        "{during} warning lines in {elapsed:.1} s"
    );
    assert!(
        (flooded - simulated).abs() < 1.0,
        "flooded {flooded:.2} dB vs simulated {simulated:.2} dB"
    );
    let reports = h.stop().await.expect("clean stop");
    for r in &reports {
        assert!(r.malformed > 0 && r.forged > 0, "{r:?}");
        assert!(r.estimate.iter().all(|x| x.is_finite()));
    }
}
