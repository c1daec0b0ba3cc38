//! docs/contract.md: the network of `diffusion run` is reachable at its `--zenoh-listen` endpoint by
//! any zenoh session that connects there (peer mode, multicast off): it sees every node's
//! updates and telemetry, and they decode (telemetry at its default 2 reports per second, each
//! with an MSD trace that checks and follows on from the previous report's). SIGTERM stops it
//! cleanly.

use std::process::Stdio;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use diffusion_proto::telemetry::msd_series;
use diffusion_proto::{WireUpdate, pb};
use prost::Message;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_outside_peer_sees_every_update_and_telemetry() {
    let _serial = crate::common::one_network_at_a_time_async().await;
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut child = crate::common::bin()
        .args(["run", "--scheme", "single-bit-sign", "--rate-hz", "500"])
        .args(["--zenoh-listen", &endpoint, "--no-api", "--no-dashboard"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut config = zenoh::Config::default();
    config.insert_json5("mode", r#""peer""#).unwrap();
    config
        .insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    config
        .insert_json5("connect/endpoints", &format!(r#"["{endpoint}"]"#))
        .unwrap();
    config.insert_json5("connect/timeout_ms", "10000").unwrap();
    let session = zenoh::open(config).await.unwrap();
    let senders: Arc<Vec<AtomicU64>> = Arc::new((0..8).map(|_| AtomicU64::new(0)).collect());
    let telemetry: Arc<Vec<AtomicU64>> = Arc::new((0..8).map(|_| AtomicU64::new(0)).collect());
    let bad = Arc::new(AtomicU64::new(0));
    let (s, b) = (senders.clone(), bad.clone());
    let _updates = session
        .declare_subscriber("diffusion/paper/node/*/update")
        .callback(
            move |sample| match WireUpdate::decode(&sample.payload().to_bytes()) {
                Ok(u) if (1..=7).contains(&u.sender) => {
                    s[u.sender as usize].fetch_add(1, Ordering::Relaxed);
                }
                _ => {
                    b.fetch_add(1, Ordering::Relaxed);
                }
            },
        )
        .await
        .unwrap();
    // per node: the last iteration reported, and reports whose trace does not follow on
    let last: Arc<Vec<AtomicU64>> = Arc::new((0..8).map(|_| AtomicU64::new(0)).collect());
    let gaps = Arc::new(AtomicU64::new(0));
    let (t, b, l, g) = (telemetry.clone(), bad.clone(), last.clone(), gaps.clone());
    let _telemetry = session
        .declare_subscriber("diffusion/paper/node/*/telemetry")
        .callback(
            move |sample| match pb::Telemetry::decode(&*sample.payload().to_bytes()) {
                Ok(m)
                    if (1..=7).contains(&m.sender)
                        && m.estimate.len() == 6
                        && msd_series(&m).is_ok_and(|s| !s.is_empty()) =>
                {
                    let k = m.sender as usize;
                    let previous = l[k].swap(m.seq, Ordering::Relaxed);
                    // (a report with no iteration since the previous one has no trace)
                    if previous != 0 && !m.msd_trace.is_empty() && m.first_seq != previous + 1 {
                        g.fetch_add(1, Ordering::Relaxed);
                    }
                    t[k].fetch_add(1, Ordering::Relaxed);
                }
                _ => {
                    b.fetch_add(1, Ordering::Relaxed);
                }
            },
        )
        .await
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    let everyone = |v: &[AtomicU64], min: u64| (1..=7).all(|k| v[k].load(Ordering::Relaxed) >= min);
    // 50 updates (50 ms at 1000 Hz), 5 reports (2.5 s at 2 per second)
    while !(everyone(&senders, 50) && everyone(&telemetry, 5)) && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    // SIGTERM stops every node cleanly: exit 0 and the summary.
    crate::common::sigterm(&child);
    let stop = Instant::now() + Duration::from_secs(15);
    while child.try_wait().unwrap().is_none() && Instant::now() < stop {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let stopped = child.try_wait().unwrap();
    if stopped.is_none() {
        let _ = child.kill();
    }
    let out = child.wait_with_output().unwrap();
    let summary = String::from_utf8_lossy(&out.stdout);
    let _ = tokio::time::timeout(Duration::from_secs(5), session.close()).await;
    let counts = |v: &[AtomicU64]| -> Vec<u64> {
        v[1..].iter().map(|c| c.load(Ordering::Relaxed)).collect()
    };
    assert!(
        everyone(&senders, 50),
        "updates per node: {:?}",
        counts(&senders)
    );
    assert!(
        everyone(&telemetry, 5),
        "telemetry per node: {:?}",
        counts(&telemetry)
    );
    assert_eq!(
        bad.load(Ordering::Relaxed),
        0,
        "messages that did not decode"
    );
    assert_eq!(
        gaps.load(Ordering::Relaxed),
        0,
        "reports whose MSD trace does not start after the previous report"
    );
    assert!(stopped.is_some_and(|s| s.success()), "SIGTERM: {stopped:?}");
    assert!(
        summary.contains("single-bit-sign: network MSD"),
        "{summary}"
    );
}
