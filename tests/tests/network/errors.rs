//! Bad arguments are errors, not panics: an unknown scheme or node index, for `run_node` and
//! for the harness; killing or restarting a node in the wrong state.

use std::sync::Arc;
use std::time::Duration;

use diffusion_estimator::Scenario;
use diffusion_harness::{Harness, HarnessConfig, HarnessError, scheme_index, simulated_mean_msd};
use diffusion_node::{NodeError, NodeSpec, run_node};
use tokio_util::sync::CancellationToken;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unknown_schemes_and_nodes_are_refused() {
    let scenario = Arc::new(Scenario::paper_fig3());
    let schemes = scenario.schemes.len();
    assert!(matches!(
        simulated_mean_msd(&scenario, schemes, 1, 1, 1..=10),
        Err(HarnessError::NoSuchScheme { .. })
    ));
    assert!(matches!(
        Harness::start(HarnessConfig::new("errors", scenario.clone(), schemes, 1)).await,
        Err(HarnessError::NoSuchScheme { .. })
    ));

    let mut config = zenoh::Config::default();
    config.insert_json5("mode", r#""peer""#).expect("mode");
    config
        .insert_json5("scouting/multicast/enabled", "false")
        .expect("multicast");
    let session = zenoh::open(config).await.expect("a session");
    let spec = NodeSpec::new("errors", scenario.clone(), schemes, 0, 1);
    let result = run_node(&session, spec, CancellationToken::new()).await;
    assert!(
        matches!(result, Err(NodeError::NoSuchScheme { index, schemes: s } ) if index == schemes && s == schemes),
        "{result:?}"
    );
    let spec = NodeSpec::new("errors", scenario.clone(), 1, 7, 1);
    let result = run_node(&session, spec, CancellationToken::new()).await;
    assert!(
        matches!(result, Err(NodeError::NoSuchNode { id: 8, nodes: 7 })),
        "{result:?}"
    );
    let _ = tokio::time::timeout(Duration::from_secs(5), session.close()).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn kill_and_restart_need_the_right_state() {
    let _serial = diffusion_harness::one_at_a_time().await;
    let scenario = Arc::new(Scenario::paper_fig3());
    let full = scheme_index(&scenario, "full").expect("full");
    let mut harness = Harness::start(HarnessConfig::new("errors-state", scenario, full, 1))
        .await
        .expect("harness starts");
    assert!(matches!(
        harness.restart(0).await,
        Err(HarnessError::WrongState { index: 0, .. })
    ));
    assert!(matches!(
        harness.kill(7).await,
        Err(HarnessError::NoSuchNode { index: 7, nodes: 7 })
    ));
    harness.kill(0).await.expect("kills");
    assert!(matches!(
        harness.kill(0).await,
        Err(HarnessError::WrongState { index: 0, .. })
    ));
    assert!(matches!(
        harness.inspect(0, Duration::from_millis(100)).await,
        Err(HarnessError::WrongState { index: 0, .. })
    ));
    harness.restart(0).await.expect("restarts");
    harness
        .wait_until(|h| h.iteration(0) >= 10, Duration::from_secs(20))
        .await
        .expect("the restarted node iterates");
    let reports = harness.stop().await.expect("clean stop");
    assert_eq!(reports.len(), 7);
}
