//! A router port that a flood cannot close. The secured paper network runs; one source
//! address (127.0.0.2) holds 3 000 idle TCP connections and 200 stalled TLS ClientHellos
//! against the router's port, opening again every one the router closes. Meanwhile:
//!
//! - node 4, stopped and started again from 127.0.0.1, links to the router (before the fix the
//!   router's TLS accept loop paused 100 ms after every failed handshake, so such a flood kept
//!   it nearly closed for minutes, and a restarting node was locked out);
//! - the six others keep iterating and cooperating through it (their rate is printed;
//!   `failoverbench --flood` measures it against the same run without the flood);
//! - a client with no certificate from 127.0.0.1 still gets no link.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};

use diffusion_estimator::Scenario;
use diffusion_harness::{ConnectionFlood, Harness, HarnessConfig, one_at_a_time, scheme_index};

const WAIT: Duration = Duration::from_secs(60);
const VICTIM: usize = 3;

fn temp_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("diffusion-lflood-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn address(endpoint: &str) -> SocketAddr {
    endpoint
        .trim_start_matches("tls/")
        .parse()
        .expect("a tls/<ip>:<port> endpoint")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restarting_node_links_through_a_connection_flood() {
    let _serial = one_at_a_time().await;
    let scenario = Arc::new(Scenario::paper_fig3());
    let certs = temp_dir("paper");
    let options = diffusion_security::CertOptions::new(scenario.nodes(), "lflood");
    diffusion_security::generate(&certs, &options).expect("certificates");
    let scheme = scheme_index(&scenario, "full").expect("a scheme of paper-fig3");
    let mut config = HarnessConfig::new("lflood", scenario.clone(), scheme, 5);
    config.security = Some(certs.clone());
    let mut h = Harness::start(config)
        .await
        .expect("the secured harness starts");
    let n = h.nodes();
    let others: Vec<usize> = (0..n).filter(|&k| k != VICTIM).collect();
    h.wait_until(|h| (0..n).all(|k| h.iteration(k) >= 500), WAIT)
        .await
        .expect("the nodes iterate");
    let target = address(h.endpoint());
    let rate = |h: &Harness| others.iter().map(|&k| h.iteration(k)).sum::<u64>();

    // the same stretch of time without the flood, for the printed ratio
    let (t0, i0) = (Instant::now(), rate(&h));
    tokio::time::sleep(Duration::from_secs(3)).await;
    let quiet = (rate(&h) - i0) as f64 / t0.elapsed().as_secs_f64();

    let flood = ConnectionFlood::start(target, "127.0.0.2".parse().expect("an address"), 3000, 200);
    tokio::time::sleep(Duration::from_secs(2)).await;
    let (t1, i1) = (Instant::now(), rate(&h));
    h.kill(VICTIM).await.expect("node 4 stops");
    let started = Instant::now();
    h.restart(VICTIM)
        .await
        .expect("node 4 links to the router during the flood");
    let linked = started.elapsed();
    h.wait_until(|h| h.iteration(VICTIM) >= 200, WAIT)
        .await
        .expect("node 4 iterates again");
    let flooded = (rate(&h) - i1) as f64 / t1.elapsed().as_secs_f64();
    // a stranger is still refused while the flood runs
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", r#""client""#).expect("mode");
    c.insert_json5("scouting/multicast/enabled", "false")
        .expect("scouting");
    c.insert_json5("connect/endpoints", &format!("[\"{}\"]", h.endpoint()))
        .expect("connect");
    if let Ok(s) = zenoh::open(c).await {
        assert_eq!(s.info().routers_zid().await.count(), 0, "a stranger linked");
        let _ = s.close().await;
    }
    let stats = flood.stop().await;
    eprintln!(
        "flood from 127.0.0.2: {} connections opened ({} attempts failed); node 4 linked {:.0} ms after its restart; the other six at {:.0} iterations/s against {:.0} without the flood ({:.0} %)",
        stats.opened,
        stats.failed,
        linked.as_secs_f64() * 1e3,
        flooded,
        quiet,
        100.0 * flooded / quiet
    );
    assert!(
        stats.opened > 3200,
        "the flood opened only {} connections",
        stats.opened
    );
    h.stop().await.expect("every node stops cleanly");
    let _ = std::fs::remove_dir_all(&certs);
}
