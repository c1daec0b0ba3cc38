//! Seven nodes, each with its own zenoh session on loopback (a clique of TCP links, multicast
//! off), run the paper network in lockstep: the result equals the simulator's trial exactly.

use std::sync::Arc;
use std::time::Duration;

use diffusion_estimator::Scenario;
use diffusion_estimator::sim::Trial;
use diffusion_node::{NodeReport, NodeSpec, run_lockstep};
use tokio_util::sync::CancellationToken;

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Node `k` listens on its own port and connects to every node before it: a clique.
async fn sessions(n: usize) -> Vec<zenoh::Session> {
    let ports: Vec<u16> = (0..n).map(|_| free_port()).collect();
    let mut out = Vec::new();
    for k in 0..n {
        let mut config = zenoh::Config::default();
        config.insert_json5("mode", r#""peer""#).unwrap();
        config
            .insert_json5("scouting/multicast/enabled", "false")
            .unwrap();
        config
            .insert_json5(
                "listen/endpoints",
                &format!(r#"["tcp/127.0.0.1:{}"]"#, ports[k]),
            )
            .unwrap();
        let connect: Vec<String> = ports[..k]
            .iter()
            .map(|p| format!(r#""tcp/127.0.0.1:{p}""#))
            .collect();
        config
            .insert_json5("connect/endpoints", &format!("[{}]", connect.join(",")))
            .unwrap();
        out.push(zenoh::open(config).await.unwrap());
    }
    out
}

async fn run_network(
    sessions: &[zenoh::Session],
    scenario: &Arc<Scenario>,
    scheme: usize,
    seed: u64,
    iterations: u64,
    drop_fraction: f64,
) -> Vec<NodeReport> {
    let shutdown = CancellationToken::new();
    let mut tasks = Vec::new();
    for (index, session) in sessions.iter().enumerate() {
        let spec = NodeSpec {
            network: format!("lockstep-test-{scheme}-{drop_fraction}"),
            scenario: scenario.clone(),
            scheme,
            index,
            seed,
            iterations,
            round_timeout: Duration::from_secs(2),
            startup_timeout: Duration::from_secs(20),
            drop_fraction,
        };
        let session = session.clone();
        let shutdown = shutdown.clone();
        tasks.push(tokio::spawn(async move {
            run_lockstep(&session, spec, shutdown).await
        }));
    }
    let mut reports = Vec::new();
    for task in tasks {
        reports.push(task.await.unwrap().unwrap());
    }
    reports
}

/// The simulator's trial with `seed` after `iterations`: the reference the nodes must match.
fn simulated(scenario: &Scenario, seed: u64, iterations: u64) -> Trial<'_> {
    let mut trial = Trial::new(scenario, seed);
    let mut msd = vec![0.0; scenario.schemes.len()];
    for _ in 0..iterations {
        trial.step(&mut msd);
    }
    trial
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lockstep_over_zenoh_equals_the_simulator() {
    let scenario = Arc::new(Scenario::paper_fig3());
    let (seed, iterations) = (4, 60);
    let sessions = sessions(scenario.nodes()).await;
    let trial = simulated(&scenario, seed, iterations);
    for (scheme, spec) in scenario.schemes.iter().enumerate() {
        let reports = run_network(&sessions, &scenario, scheme, seed, iterations, 0.0).await;
        for r in &reports {
            assert_eq!(r.iterations, iterations);
            assert_eq!(
                &r.estimate[..],
                trial.network(scheme).estimate(r.index),
                "{} node {}",
                spec.label,
                r.index + 1
            );
        }
    }
    for s in sessions {
        let _ = tokio::time::timeout(Duration::from_secs(5), s.close()).await;
    }
}

/// With 1%, 10% and 30% of the updates never published, every lost update is replaced by a
/// resync from the sender's state within its round: the run still equals the simulator
/// exactly, and the resyncs are counted.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lost_updates_are_resynced_exactly() {
    let scenario = Arc::new(Scenario::paper_fig3());
    let (seed, iterations) = (6, 60);
    let sessions = sessions(scenario.nodes()).await;
    let trial = simulated(&scenario, seed, iterations);
    let sign = 3;
    for drop_fraction in [0.01, 0.1, 0.3] {
        let reports =
            run_network(&sessions, &scenario, sign, seed, iterations, drop_fraction).await;
        let resyncs: u64 = reports.iter().map(|r| r.counters.resyncs).sum();
        if drop_fraction >= 0.1 {
            assert!(resyncs > 0, "no resync at {drop_fraction}");
        }
        for r in &reports {
            assert!(r.msd.is_finite());
            assert_eq!(
                &r.estimate[..],
                trial.network(sign).estimate(r.index),
                "loss {drop_fraction}"
            );
        }
    }
    for s in sessions {
        let _ = tokio::time::timeout(Duration::from_secs(5), s.close()).await;
    }
}
