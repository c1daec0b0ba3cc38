//! The dashboard on a live network (issue 5): the 7-node paper network over zenoh with the
//! control service, the dashboard on the harness's observer session into an in-memory
//! recording. A scheme change made through the control API shows up in the recording: one
//! `events/config` entry naming the new version and scheme, and `nodes/<k>/payload_bits`
//! going from 384 to 1.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

use diffusion_dashboard::rerun::{self, log::Chunk, log::LogMsg};
use diffusion_dashboard::{Dashboard, DashboardSpec, Sink, entities};
use diffusion_estimator::Scenario;
use diffusion_harness::{
    ApiOptions, Harness, HarnessConfig, Method, StatusCode, one_at_a_time, scheme_index,
};
use diffusion_node::Mode;
use serde_json::json;
use tokio_util::sync::CancellationToken;

/// Per entity path: the texts and the scalar values logged, in the order of the chunks.
#[derive(Debug, Default)]
struct Logged {
    texts: BTreeMap<String, Vec<String>>,
    scalars: BTreeMap<String, Vec<f64>>,
}

fn logged(msgs: impl IntoIterator<Item = LogMsg>) -> Logged {
    let scalars = rerun::Scalars::descriptor_scalars().component;
    let text = rerun::TextLog::descriptor_text().component;
    let iteration = rerun::TimelineName::from(entities::ITERATION);
    let mut out = Logged::default();
    for msg in msgs {
        let LogMsg::ArrowMsg(store, arrow) = msg else {
            continue;
        };
        if !store.is_recording() {
            continue;
        }
        let chunk = Chunk::from_arrow_msg(&arrow).expect("a chunk");
        let path = chunk.entity_path().to_string();
        let path = path.trim_start_matches('/').to_string();
        for v in chunk.iter_slices::<String>(text) {
            out.texts
                .entry(path.clone())
                .or_default()
                .extend(v.iter().map(|s| s.to_string()));
        }
        let mut rows: Vec<(i64, f64)> = chunk
            .iter_component_indices(iteration, scalars)
            .zip(chunk.iter_slices::<f64>(scalars))
            .filter_map(|((t, _), v)| v.first().map(|x| (t.as_i64(), *x)))
            .collect();
        rows.sort_by_key(|r| r.0);
        out.scalars
            .entry(path)
            .or_default()
            .extend(rows.into_iter().map(|r| r.1));
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_config_change_through_the_api_shows_up_in_the_recording() {
    let _serial = one_at_a_time().await;
    let scenario = Arc::new(Scenario::paper_fig3());
    let full = scheme_index(&scenario, "full").expect("paper-fig3 has full");
    let mut config = HarnessConfig::new("dashboard-live", scenario.clone(), full, 3);
    config.mode = Mode::FreeRunning {
        rate_hz: Some(500.0),
    };
    config.control = Some(ApiOptions::default());
    let h = Harness::start(config).await.expect("harness starts");
    let session = h.observer().expect("the observer session").clone();
    let dashboard = Dashboard::start(
        &session,
        DashboardSpec::new("dashboard-live", scenario, Sink::Memory),
        CancellationToken::new(),
    )
    .await
    .expect("the dashboard starts");
    let memory = dashboard.memory().expect("a memory sink");
    h.wait_until(
        |h| (0..h.nodes()).all(|k| h.iteration(k) > 300),
        Duration::from_secs(60),
    )
    .await
    .expect("the network runs");
    let r = h
        .api(
            Method::PATCH,
            "/v1/network",
            Some(json!({"scheme": {"name": "single-bit-sign"}})),
            &[],
        )
        .await
        .expect("the router answers");
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    let switched = (0..h.nodes()).map(|k| h.iteration(k)).max().unwrap_or(0);
    h.wait_until(
        |h| (0..h.nodes()).all(|k| h.iteration(k) > switched + 300),
        Duration::from_secs(60),
    )
    .await
    .expect("the network runs on");
    let report = dashboard.finish().await.expect("the dashboard finishes");
    h.stop().await.expect("clean stop");

    let got = logged(memory.take());
    let configs = got
        .texts
        .get(entities::EVENTS_CONFIG)
        .cloned()
        .unwrap_or_default();
    let v1: Vec<&String> = configs
        .iter()
        .filter(|t| t.contains("version 1") && t.contains("single-bit-sign"))
        .collect();
    assert_eq!(
        v1.len(),
        1,
        "one events/config entry for version 1: {configs:?}"
    );
    for k in 1..=7 {
        let bits = got
            .scalars
            .get(&entities::node_payload_bits(k))
            .unwrap_or_else(|| panic!("no payload bits of node {k}"));
        assert!(
            bits.contains(&384.0),
            "node {k} sent 384 bits under full: {bits:?}"
        );
        assert_eq!(bits.last(), Some(&1.0), "node {k} ends at 1 bit: {bits:?}");
    }
    // the dashboard subscribed once the nodes were running: it has every iteration from then on
    let network = &got.scalars[entities::NETWORK_MSD_DB];
    assert!(network.len() >= 300, "{} network points", network.len());
    assert_eq!(network.len() as u64, report.stats.network_points);
    assert!(
        report
            .stats
            .last_iteration
            .is_some_and(|t| t > switched + 250),
        "{:?}",
        report.stats
    );
    assert_eq!(
        report.stats.received,
        report.stats.logged
            + report.stats.decimated
            + report.stats.repeated
            + report.stats.malformed
    );
    eprintln!("dashboard: {:?}; events/config: {configs:?}", report.stats);
}
