//! Handler tests with `oneshot` on the paper network: scheme switches, step sizes and weights,
//! versions and ETags, laggards, concurrency, analysis, metrics, the OpenAPI document, `serve`.

use std::sync::Arc;
use std::time::Duration;

use crate::common::{Call, FakeNodes, TOKEN, app, version};
use axum::http::{Method, StatusCode};
use diffusion_control::{
    ApiOptions, ApplyFuture, ApplyOutcome, ControlState, NodeLive, Nodes, StartError, ValidConfig,
    Versioned, router, serve,
};
use diffusion_estimator::Scenario;
use diffusion_estimator::scheme::SchemeKind;
use serde_json::{Value, json};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_util::sync::CancellationToken;

#[tokio::test(flavor = "multi_thread")]
async fn scheme_switches_are_versioned_and_reach_every_node() {
    let (app, nodes, _) = app(FakeNodes::new(7), Some(TOKEN));
    let start = Call::get("/v1/network").send(&app).await;
    assert_eq!(start.status, StatusCode::OK);
    assert_eq!(start.etag(), Some("\"0\""));
    let body = start.json();
    assert_eq!(body["version"], 0);
    assert_eq!(body["scheme"], json!({"name": "full"}));
    assert_eq!(body["nodes"], 7);
    assert_eq!(body["dimension"], 6);
    assert_eq!(body["payload_bits_per_node_iteration"], 384);
    assert_eq!(
        body["combination"],
        json!({"rule": "scaled-metropolis", "alpha": 0.1})
    );
    assert_eq!(body["mu"], json!(vec![0.3; 7]));
    // the weights on the graph's links (7 + 2 x 9 values), the matrix on its own path
    assert_eq!(body["weights"]["rule"], "links");
    assert_eq!(
        body["weights"]["self_weights"].as_array().map(Vec::len),
        Some(7)
    );
    assert_eq!(body["weights"]["links"].as_array().map(Vec::len), Some(18));
    assert_eq!(
        body["weights"]["links"][0],
        json!({"node": 1, "neighbour": 2, "weight": 0.025})
    );
    let matrix = Call::get("/v1/network/matrix").send(&app).await;
    assert_eq!(matrix.status, StatusCode::OK);
    assert_eq!(matrix.etag(), Some("\"0\""));
    assert_eq!(matrix.json()["rule"], "matrix");
    assert_eq!(matrix.json()["rows"][0][1], 0.025);

    let reply = Call::patch(
        "/v1/network",
        r#"{"scheme": {"name": "reduced-dim", "r": 2}, "mu": 0.2}"#,
    )
    .send(&app)
    .await;
    assert_eq!(reply.status, StatusCode::OK, "{}", reply.text);
    assert_eq!(reply.etag(), Some("\"1\""));
    let body = reply.json();
    assert_eq!(body["version"], 1);
    assert_eq!(body["outcome"]["applied"], json!([1, 2, 3, 4, 5, 6, 7]));
    assert_eq!(body["outcome"]["pending"], json!([]));
    assert_eq!(
        body["network"]["scheme"],
        json!({"name": "reduced-dim", "r": 2})
    );

    let now = Call::get("/v1/network").send(&app).await.json();
    assert_eq!(now["version"], 1);
    assert_eq!(now["scheme"], json!({"name": "reduced-dim", "r": 2}));
    assert_eq!(now["mu"], json!(vec![0.2; 7]));
    assert_eq!(
        now["sigma"],
        json!(vec![0.5; 7]),
        "reduced-dim's default sigma"
    );
    assert_eq!(now["payload_bits_per_node_iteration"], 128);

    let reply = Call::patch("/v1/network", r#"{"scheme": {"name": "single-bit-sign"}}"#)
        .send(&app)
        .await;
    assert_eq!(reply.status, StatusCode::OK, "{}", reply.text);
    let now = Call::get("/v1/network").send(&app).await.json();
    assert_eq!(now["version"], 2);
    assert_eq!(now["scheme"], json!({"name": "single-bit-sign"}));
    assert_eq!(now["sigma"], json!(vec![0.01; 7]));
    assert_eq!(now["projection_std"], 0.1);
    assert_eq!(now["mu"], json!(vec![0.2; 7]), "mu is kept across schemes");
    assert_eq!(now["payload_bits_per_node_iteration"], 1);

    let analysis = Call::get("/v1/analysis").send(&app).await.json();
    assert_eq!(analysis["version"], 2);
    assert_eq!(analysis["scheme"]["name"], "single-bit-sign");
    assert_eq!(analysis["mean_stable"], true);
    assert!(analysis["theory_steady_state_msd_db"].is_null());

    // every node got both versions, in order, and runs the last
    let versions: Vec<u64> = nodes.distributed().iter().map(|v| v.version).collect();
    assert_eq!(versions, vec![1, 2]);
    assert_eq!(
        nodes.distributed()[1].config.scheme(),
        SchemeKind::SingleBitSign
    );
    for id in 1..=7 {
        assert_eq!(nodes.version_of(id), Some(2));
        let node = Call::get(&format!("/v1/nodes/{id}"))
            .send(&app)
            .await
            .json();
        assert_eq!(node["live"]["config_version"], 2);
        assert_eq!(node["scheme"]["name"], "single-bit-sign");
    }
}

/// The frontier schemes switch like `reduced-dim`: each with its own level, versioned, applied
/// by every node, shown by GET with its level and its payload bits.
#[tokio::test(flavor = "multi_thread")]
async fn frontier_schemes_switch_with_their_levels() {
    let (app, nodes, _) = app(FakeNodes::new(7), Some(TOKEN));
    let steps = [
        (
            json!({"name": "adaptive-single-bit"}),
            SchemeKind::AdaptiveSingleBit,
            1,
            (1.0, 1.0),
        ),
        (
            json!({"name": "quantized-differential", "bits": 2}),
            SchemeKind::QuantizedDifferential { bits: 2 },
            12,
            (1.0, 1.0),
        ),
        (
            json!({"name": "quantized-differential", "bits": 16}),
            SchemeKind::QuantizedDifferential { bits: 16 },
            96,
            (1.0, 1.0),
        ),
        (
            json!({"name": "partial-diffusion", "coords": 1}),
            SchemeKind::PartialDiffusion { coords: 1 },
            64,
            (1.0, 1.0),
        ),
        (
            json!({"name": "partial-diffusion", "coords": 6}),
            SchemeKind::PartialDiffusion { coords: 6 },
            384,
            (1.0, 1.0),
        ),
        (
            json!({"name": "batched-single-bit", "batch": 4}),
            SchemeKind::BatchedSingleBit { batch: 4 },
            1,
            (1.0, 1.0),
        ),
        (
            json!({"name": "batched-single-bit", "batch": 1024}),
            SchemeKind::BatchedSingleBit { batch: 1024 },
            1,
            (1.0, 1.0),
        ),
    ];
    for (i, (scheme, kind, bits, (sigma, std))) in steps.iter().enumerate() {
        let version = i as u64 + 1;
        let body = json!({ "scheme": scheme }).to_string();
        let reply = Call::patch("/v1/network", &body).send(&app).await;
        assert_eq!(reply.status, StatusCode::OK, "{body}: {}", reply.text);
        assert_eq!(reply.etag(), Some(format!("\"{version}\"").as_str()));
        let change = reply.json();
        assert_eq!(change["version"], version);
        assert_eq!(change["outcome"]["applied"], json!([1, 2, 3, 4, 5, 6, 7]));
        assert_eq!(change["outcome"]["pending"], json!([]));
        assert_eq!(change["network"]["scheme"], *scheme);

        let now = Call::get("/v1/network").send(&app).await.json();
        assert_eq!(now["version"], version);
        assert_eq!(now["scheme"], *scheme, "GET shows the level, nothing else");
        assert_eq!(now["payload_bits_per_node_iteration"], *bits, "{kind}");
        assert_eq!(
            now["sigma"],
            json!(vec![*sigma; 7]),
            "{kind}'s default sigma"
        );
        assert_eq!(now["projection_std"], *std, "{kind}");
        assert_eq!(now["mu"], json!(vec![0.3; 7]));

        let analysis = Call::get("/v1/analysis").send(&app).await.json();
        assert_eq!(analysis["version"], version);
        assert_eq!(analysis["scheme"], *scheme);
        assert_eq!(analysis["mean_stable"], true);
        assert!(analysis["note"].is_string(), "{analysis}");

        let node = Call::get("/v1/nodes/4").send(&app).await.json();
        assert_eq!(node["scheme"], *scheme);
        assert_eq!(node["live"]["config_version"], version);

        let last = nodes.distributed().last().cloned().expect("distributed");
        assert_eq!(last.version, version);
        assert_eq!(last.config.scheme(), *kind);
        for id in 1..=7 {
            assert_eq!(nodes.version_of(id), Some(version));
        }
    }
    // back to where it started
    let reply = Call::patch("/v1/network", r#"{"scheme": {"name": "full"}}"#)
        .send(&app)
        .await;
    assert_eq!(reply.status, StatusCode::OK, "{}", reply.text);
    let now = Call::get("/v1/network").send(&app).await.json();
    assert_eq!(now["scheme"], json!({"name": "full"}));
    assert_eq!(now["payload_bits_per_node_iteration"], 384);
    assert_eq!(now["sigma"], json!(vec![1.0; 7]));
}

#[tokio::test(flavor = "multi_thread")]
async fn step_sizes_and_weights_change_and_show() {
    let (app, nodes, state) = app(FakeNodes::new(7), Some(TOKEN));
    let per_node = r#"{"mu": [0.1, 0.2, 0.3, 0.3, 0.3, 0.2, 0.1]}"#;
    assert_eq!(
        Call::patch("/v1/network", per_node).send(&app).await.status,
        StatusCode::OK
    );
    let now = Call::get("/v1/network").send(&app).await.json();
    assert_eq!(now["mu"], json!([0.1, 0.2, 0.3, 0.3, 0.3, 0.2, 0.1]));

    let reply = Call::patch("/v1/network", r#"{"combination": {"rule": "metropolis"}}"#)
        .send(&app)
        .await;
    assert_eq!(reply.status, StatusCode::OK, "{}", reply.text);
    let now = Call::get("/v1/network").send(&app).await.json();
    assert_eq!(now["combination"], json!({"rule": "metropolis"}));
    // node 1 (closed degree 3) and node 2 (closed degree 4): 1/4
    let matrix = Call::get("/v1/network/matrix").send(&app).await.json();
    assert_eq!(matrix["rows"][0][1], 0.25);

    // an explicit matrix: the paper graph, each node keeps half and splits half
    let topology = &Scenario::paper_fig3().topology;
    let rows: Vec<Vec<f64>> = (0..7)
        .map(|i| {
            let share = 0.5 / topology.neighbours(i).len() as f64;
            (0..7)
                .map(|k| {
                    if k == i {
                        0.5
                    } else if topology.are_linked(i, k) {
                        share
                    } else {
                        0.0
                    }
                })
                .collect()
        })
        .collect();
    let body = json!({"combination": {"rule": "matrix", "rows": rows}}).to_string();
    let reply = Call::patch("/v1/network", &body).send(&app).await;
    assert_eq!(reply.status, StatusCode::OK, "{}", reply.text);
    let now = Call::get("/v1/network").send(&app).await.json();
    assert_eq!(
        Call::get("/v1/network/matrix").send(&app).await.json()["rows"],
        json!(rows)
    );
    assert_eq!(now["version"], 3);
    assert_eq!(
        nodes.distributed()[2].config.weights_row_major()[..7],
        rows[0][..]
    );

    // one node's step sizes
    let reply = Call::patch("/v1/nodes/3", r#"{"mu": 0.05, "sigma": 0.7}"#)
        .send(&app)
        .await;
    assert_eq!(reply.status, StatusCode::OK, "{}", reply.text);
    assert_eq!(reply.json()["network"]["mu"][2], 0.05);
    let node = Call::get("/v1/nodes/3").send(&app).await;
    assert_eq!(node.etag(), Some("\"4\""));
    let node = node.json();
    assert_eq!(node["id"], 3);
    assert_eq!(node["mu"], 0.05);
    assert_eq!(node["sigma"], 0.7);
    assert_eq!(node["self_weight"], 0.5);
    // node 3 links 1, 2 and 5
    let ids: Vec<u64> = node["neighbours"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n["id"].as_u64().unwrap())
        .collect();
    assert_eq!(ids, vec![1, 2, 5]);
    assert_eq!(node["live"]["id"], 3);
    assert_eq!(node["live"]["config_version"], 4);
    let others = Call::get("/v1/network").send(&app).await.json();
    assert_eq!(others["mu"][1], 0.2);
    assert_eq!(others["sigma"][1], 1.0);

    // the scheme is accepted on a node only when it is the network's
    let reply = Call::patch("/v1/nodes/3", r#"{"scheme": {"name": "full"}, "mu": 0.06}"#)
        .send(&app)
        .await;
    assert_eq!(reply.status, StatusCode::OK, "{}", reply.text);
    assert_eq!(state.current().version, 5);
    assert_eq!(state.current().config.mu()[2], 0.06);
}

/// The links `GET /v1/network` shows are a combination a PATCH takes: a uniform matrix (not
/// symmetric, so both directions of every link) goes out as links and comes back exactly.
#[tokio::test(flavor = "multi_thread")]
async fn links_round_trip_through_the_api() {
    let (app, nodes, _) = app(FakeNodes::new(7), None);
    let reply = Call::patch("/v1/network", r#"{"combination": {"rule": "uniform"}}"#)
        .send(&app)
        .await;
    assert_eq!(reply.status, StatusCode::OK, "{}", reply.text);
    let matrix = Call::get("/v1/network/matrix").send(&app).await.json();
    let links = Call::get("/v1/network").send(&app).await.json()["weights"].clone();
    assert_eq!(links["links"].as_array().map(Vec::len), Some(18));
    let body = json!({"combination": links}).to_string();
    let reply = Call::patch("/v1/network", &body).send(&app).await;
    assert_eq!(reply.status, StatusCode::OK, "{}", reply.text);
    assert_eq!(reply.json()["version"], 2);
    assert_eq!(reply.json()["network"]["combination"]["rule"], "links");
    assert_eq!(
        Call::get("/v1/network/matrix").send(&app).await.json(),
        matrix
    );
    let sent = nodes.distributed();
    assert_eq!(
        sent[sent.len() - 1].config.weights().matrix(),
        sent[sent.len() - 2].config.weights().matrix()
    );
    // a link off the graph (nodes 1 and 7 are not neighbours) is refused, naming it
    let bad = json!({"combination": {"rule": "links", "self_weights": vec![1.0; 7],
        "links": [{"node": 1, "neighbour": 7, "weight": 0.0}]}})
    .to_string();
    let reply = Call::patch("/v1/network", &bad).send(&app).await;
    assert_eq!(
        reply.status,
        StatusCode::UNPROCESSABLE_ENTITY,
        "{}",
        reply.text
    );
    assert!(reply.text.contains("(1,7)"), "{}", reply.text);
}

#[tokio::test(flavor = "multi_thread")]
async fn a_node_that_never_acks_is_named_in_a_504_and_the_version_stays() {
    let (app, nodes, _) = app(FakeNodes::new(7).never_ack(4), Some(TOKEN));
    let started = std::time::Instant::now();
    let reply = Call::patch("/v1/network", r#"{"scheme": {"name": "single-bit-sign"}}"#)
        .send(&app)
        .await;
    assert!(started.elapsed() >= Duration::from_millis(150));
    assert_eq!(reply.status, StatusCode::GATEWAY_TIMEOUT, "{}", reply.text);
    assert!(reply.content_type().starts_with("application/json"));
    assert_eq!(reply.etag(), Some("\"1\""));
    let error = &reply.json()["error"];
    assert_eq!(error["code"], "apply_timeout");
    assert_eq!(error["version"], 1);
    assert_eq!(error["pending"], json!([4]));
    assert_eq!(error["applied"], json!([1, 2, 3, 5, 6, 7]));
    let message = error["message"].as_str().unwrap();
    assert!(message.contains("node(s) 4 did not apply"), "{message}");
    // accepted at the new version: the others run it, node 4 does not yet
    assert_eq!(version(&app).await, 1);
    for id in [1, 2, 3, 5, 6, 7] {
        assert_eq!(nodes.version_of(id), Some(1));
    }
    assert_eq!(nodes.version_of(4), Some(0));
    let node4 = Call::get("/v1/nodes/4").send(&app).await.json();
    assert_eq!(node4["version"], 1);
    assert_eq!(node4["live"]["config_version"], 0);
}

#[tokio::test(flavor = "multi_thread")]
async fn nodes_that_are_down_are_not_waited_for() {
    let (app, nodes, _) = app(FakeNodes::new(7), None);
    nodes.set_alive(6, false);
    let started = std::time::Instant::now();
    // no token configured: no Authorization needed
    let reply = Call::patch("/v1/network", r#"{"mu": 0.25}"#)
        .without("authorization")
        .send(&app)
        .await;
    assert_eq!(reply.status, StatusCode::OK, "{}", reply.text);
    assert!(started.elapsed() < Duration::from_millis(150));
    let outcome = &reply.json()["outcome"];
    assert_eq!(outcome["not_live"], json!([6]));
    assert_eq!(outcome["applied"], json!([1, 2, 3, 4, 5, 7]));
    let health = Call::get("/healthz").send(&app).await.json();
    assert_eq!(
        health,
        json!({"status": "ok", "version": 1, "nodes": 7, "nodes_alive": 6})
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn if_match_guards_against_lost_updates() {
    let (app, _, _) = app(FakeNodes::new(7), Some(TOKEN));
    let first = Call::patch("/v1/network", r#"{"mu": 0.2}"#)
        .header("if-match", "\"0\"")
        .send(&app)
        .await;
    assert_eq!(first.status, StatusCode::OK);
    // a second writer that read version 0 too
    let stale = Call::patch("/v1/network", r#"{"mu": 0.1}"#)
        .header("if-match", "\"0\"")
        .send(&app)
        .await;
    assert_eq!(stale.status, StatusCode::CONFLICT, "{}", stale.text);
    let error = &stale.json()["error"];
    assert_eq!(error["code"], "version_conflict");
    assert!(
        error["message"]
            .as_str()
            .unwrap()
            .contains("current version is 1")
    );
    assert_eq!(version(&app).await, 1);
    // the current version (1), a list that holds it (2), any
    for tag in ["\"1\"", "\"7\", \"2\"", "*"] {
        let reply = Call::patch("/v1/network", r#"{"mu": 0.1}"#)
            .header("if-match", tag)
            .send(&app)
            .await;
        assert_eq!(reply.status, StatusCode::OK, "{tag}: {}", reply.text);
    }
    assert_eq!(version(&app).await, 4);
}

#[tokio::test(flavor = "multi_thread")]
async fn concurrent_changes_on_one_version_one_wins() {
    let (app, nodes, _) = app(FakeNodes::new(7), Some(TOKEN));
    let send = |mu: f64| {
        let app = app.clone();
        tokio::spawn(async move {
            Call::patch("/v1/network", &format!("{{\"mu\": {mu}}}"))
                .header("if-match", "\"0\"")
                .send(&app)
                .await
                .status
        })
    };
    let (a, b) = (send(0.2), send(0.1));
    let mut statuses = vec![a.await.unwrap(), b.await.unwrap()];
    statuses.sort();
    assert_eq!(statuses, vec![StatusCode::OK, StatusCode::CONFLICT]);
    assert_eq!(version(&app).await, 1);
    assert_eq!(nodes.distributed().len(), 1);
}

#[tokio::test(flavor = "multi_thread")]
async fn analysis_reports_theory_for_full() {
    let (app, _, _) = app(FakeNodes::new(7), None);
    let reply = Call::get("/v1/analysis").send(&app).await;
    assert_eq!(reply.status, StatusCode::OK);
    let a = reply.json();
    assert_eq!(a["scheme"], json!({"name": "full"}));
    assert_eq!(a["mean_stable"], true);
    // 1 - mu r_u = 0.97 for every node
    assert!((a["spectral_radius"].as_f64().unwrap() - 0.97).abs() < 1e-12);
    let msd = a["theory_steady_state_msd_db"].as_f64().unwrap();
    assert!(msd.is_finite() && msd < -10.0, "{msd}");
    // the same numbers `diffusion analyze` computes
    let s = Scenario::paper_fig3();
    let direct = diffusion_estimator::analysis::analyze_scheme(&s.weights, &s.data, &s.schemes[1]);
    assert_eq!(Some(msd), direct.theory_steady_state_msd_db);
}

#[tokio::test(flavor = "multi_thread")]
async fn metrics_are_prometheus_text() {
    let (app, nodes, _) = app(FakeNodes::new(7), None);
    let mut three = NodeLive::new(3);
    three.seq = 120;
    three.msd = Some(0.0025);
    three.payload_bits_sent = 120 * 384;
    three.updates_dropped = 2;
    three.resyncs = 1;
    nodes.set_live(three);
    let reply = Call::get("/metrics").send(&app).await;
    assert_eq!(reply.status, StatusCode::OK);
    assert!(
        reply
            .content_type()
            .starts_with("text/plain; version=0.0.4")
    );
    let text = &reply.text;
    for line in [
        "diffusion_config_version 0",
        "# TYPE diffusion_node_payload_bits_sent_total counter",
        "diffusion_node_msd{node=\"3\"} 0.0025",
        "diffusion_node_payload_bits_sent_total{node=\"3\"} 46080",
        "diffusion_node_updates_dropped_total{node=\"3\"} 2",
        "diffusion_node_resyncs_total{node=\"3\"} 1",
        "diffusion_node_config_version{node=\"7\"} 0",
        "diffusion_node_seq{node=\"3\"} 120",
    ] {
        assert!(
            text.lines().any(|l| l == line),
            "missing {line:?} in\n{text}"
        );
    }
}

/// Every identity's seconds to expiry: the service's own certificate and each node's as its
/// telemetry tells it; nothing of the kind on a plaintext network.
#[tokio::test(flavor = "multi_thread")]
async fn metrics_give_every_identitys_seconds_to_expiry() {
    let (app, _, _) = app(FakeNodes::new(7), None);
    let text = Call::get("/metrics").send(&app).await.text;
    assert!(
        !text.contains("diffusion_identity_expiry_seconds"),
        "{text}"
    );

    let nodes = Arc::new(FakeNodes::new(7));
    let now = std::time::SystemTime::now();
    let day = Duration::from_secs(86_400);
    let options = ApiOptions {
        own_certificate: Some(diffusion_control::CertificateExpiry {
            identity: "control".into(),
            not_after: now + 40 * day,
        }),
        ..ApiOptions::default()
    };
    let state = ControlState::from_scenario(
        Arc::new(Scenario::paper_fig3()),
        1,
        Arc::clone(&nodes) as Arc<dyn Nodes>,
        options,
    )
    .expect("starts");
    let unix = |t: std::time::SystemTime| {
        t.duration_since(std::time::UNIX_EPOCH)
            .expect("after 1970")
            .as_secs()
    };
    let mut three = NodeLive::new(3);
    three.certificate_expires_unix = Some(unix(now + 10 * day));
    nodes.set_live(three);
    let mut five = NodeLive::new(5);
    five.certificate_expires_unix = Some(unix(now - day));
    nodes.set_live(five);
    let text = Call::get("/metrics").send(&router(state)).await.text;
    let value = |identity: &str| -> f64 {
        let prefix = format!("diffusion_identity_expiry_seconds{{identity=\"{identity}\"}} ");
        text.lines()
            .find_map(|l| l.strip_prefix(&prefix))
            .unwrap_or_else(|| panic!("no {identity} in\n{text}"))
            .parse()
            .expect("a number")
    };
    let days = |secs: f64| secs / 86_400.0;
    assert!((days(value("control")) - 40.0).abs() < 0.01, "{text}");
    assert!((days(value("node-3")) - 10.0).abs() < 0.01, "{text}");
    assert!(
        (days(value("node-5")) + 1.0).abs() < 0.01,
        "expired: negative\n{text}"
    );
    assert!(text.contains("# TYPE diffusion_identity_expiry_seconds gauge"));
    assert!(
        !text.contains("identity=\"node-1\""),
        "node 1 reported no expiry"
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn openapi_lists_every_path_and_schema() {
    let (app, _, _) = app(FakeNodes::new(7), None);
    let reply = Call::get("/openapi.json").send(&app).await;
    assert_eq!(reply.status, StatusCode::OK);
    assert!(reply.content_type().starts_with("application/json"));
    let doc: Value = reply.json();
    assert!(doc["openapi"].as_str().unwrap().starts_with("3."));
    let paths = doc["paths"].as_object().unwrap();
    for (path, methods) in [
        ("/v1/network", &["get", "patch"][..]),
        ("/v1/network/matrix", &["get"]),
        ("/v1/nodes/{k}", &["get", "patch"]),
        ("/v1/analysis", &["get"]),
        ("/healthz", &["get"]),
        ("/metrics", &["get"]),
        ("/openapi.json", &["get"]),
    ] {
        for method in methods {
            assert!(
                paths.get(path).and_then(|p| p.get(*method)).is_some(),
                "{method} {path} missing"
            );
        }
    }
    assert_eq!(paths.len(), 7);
    let schemas = doc["components"]["schemas"].as_object().unwrap();
    for schema in [
        "NetworkPatch",
        "NodePatch",
        "NetworkView",
        "NodeView",
        "ChangeView",
        "AnalysisView",
        "HealthView",
        "ErrorBody",
        "ErrorDetail",
        "NodeLive",
        "ApplyOutcome",
        "Combination",
        "SchemeBody",
        "SchemeName",
        "PerNode",
    ] {
        assert!(schemas.contains_key(schema), "schema {schema} missing");
    }
    // every scheme name, and each level with the range the API accepts (schemathesis fuzzes
    // the API from this document)
    let names: Vec<&str> = schemas["SchemeName"]["enum"]
        .as_array()
        .unwrap_or_else(|| panic!("{}", schemas["SchemeName"]))
        .iter()
        .filter_map(Value::as_str)
        .collect();
    assert_eq!(names, diffusion_estimator::scheme::SchemeKind::NAMES);
    let body = &schemas["SchemeBody"];
    assert_eq!(body["required"], json!(["name"]), "{body}");
    assert_eq!(body["additionalProperties"], false, "{body}");
    for (level, min, max) in [
        ("r", 1, None),
        ("bits", 2, Some(16)),
        ("coords", 1, None),
        ("batch", 1, Some(1024)),
    ] {
        let p = &body["properties"][level];
        assert_eq!(p["minimum"], min, "{level}: {body}");
        assert_eq!(p["maximum"], json!(max), "{level}: {body}");
        assert!(
            p["description"]
                .as_str()
                .is_some_and(|d| d.contains("required for")),
            "{level}: {body}"
        );
        let types = p["type"].to_string();
        assert!(
            types.contains("integer") && types.contains("null"),
            "{level}: {body}"
        );
    }
    assert_eq!(
        doc["components"]["securitySchemes"]["bearer"]["scheme"],
        "bearer"
    );
    let patch = &paths["/v1/network"]["patch"];
    assert!(patch["responses"]["504"].is_object());
    let if_match = patch["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "If-Match")
        .expect("If-Match documented");
    assert_eq!(if_match["in"], "header");
    assert_eq!(if_match["schema"]["type"], "string");
}

/// Distributes nothing and never resolves by itself: the request timeout must answer.
struct Hanging;

impl Nodes for Hanging {
    fn apply(&self, _: Arc<Versioned<ValidConfig>>, _: Duration) -> ApplyFuture<'_> {
        Box::pin(std::future::pending::<ApplyOutcome>())
    }
    fn live(&self) -> Vec<NodeLive> {
        Vec::new()
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn the_request_timeout_answers_in_json() {
    let options = ApiOptions {
        token: None,
        apply_timeout: Duration::from_millis(50),
        request_timeout: Duration::from_millis(300),
        state_file: None,
        ..ApiOptions::default()
    };
    let state = ControlState::from_scenario(
        Arc::new(Scenario::paper_fig3()),
        1,
        Arc::new(Hanging),
        options,
    )
    .unwrap();
    let app = router(state.clone());
    let reply = Call::patch("/v1/network", r#"{"mu": 0.2}"#)
        .send(&app)
        .await;
    assert_eq!(reply.status, StatusCode::SERVICE_UNAVAILABLE);
    assert_eq!(reply.json()["error"]["code"], "request_timeout");
    // accepted before distribution, so it stays
    assert_eq!(state.current().version, 1);
}

#[test]
fn bad_options_are_refused() {
    let start = |options: ApiOptions| {
        ControlState::from_scenario(
            Arc::new(Scenario::paper_fig3()),
            1,
            Arc::new(FakeNodes::new(7)),
            options,
        )
        .err()
    };
    let empty = ApiOptions {
        token: Some(String::new()),
        ..ApiOptions::default()
    };
    assert_eq!(start(empty), Some(StartError::EmptyToken));
    let inverted = ApiOptions {
        apply_timeout: Duration::from_secs(30),
        request_timeout: Duration::from_secs(5),
        ..ApiOptions::default()
    };
    assert!(matches!(start(inverted), Some(StartError::Timeouts { .. })));
    let too_many = ControlState::from_scenario(
        Arc::new(Scenario::paper_fig3()),
        1,
        Arc::new(FakeNodes::new(8)),
        ApiOptions::default(),
    );
    assert!(matches!(
        too_many.err(),
        Some(StartError::NodeOutOfRange { node: 8, .. })
    ));
    let bad_index = ControlState::from_scenario(
        Arc::new(Scenario::paper_fig3()),
        9,
        Arc::new(FakeNodes::new(7)),
        ApiOptions::default(),
    );
    assert!(matches!(bad_index.err(), Some(StartError::Invalid(_))));
}

#[tokio::test(flavor = "multi_thread")]
async fn serve_answers_over_tcp_and_shuts_down_gracefully() {
    let (_, _, state) = app(FakeNodes::new(7), None);
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let shutdown = CancellationToken::new();
    let server = tokio::spawn(serve(listener, state, shutdown.clone()));
    let mut stream = tokio::net::TcpStream::connect(addr).await.unwrap();
    stream
        .write_all(b"GET /healthz HTTP/1.1\r\nHost: test\r\nConnection: close\r\n\r\n")
        .await
        .unwrap();
    let mut response = String::new();
    stream.read_to_string(&mut response).await.unwrap();
    assert!(response.starts_with("HTTP/1.1 200"), "{response}");
    assert!(response.contains("\"status\":\"ok\""), "{response}");
    shutdown.cancel();
    tokio::time::timeout(Duration::from_secs(5), server)
        .await
        .expect("serve stops after shutdown")
        .unwrap()
        .unwrap();
}

#[tokio::test(flavor = "multi_thread")]
async fn unknown_routes_and_methods_answer_in_json() {
    let (app, _, _) = app(FakeNodes::new(7), None);
    let reply = Call::get("/v1/nope").send(&app).await;
    assert_eq!(reply.status, StatusCode::NOT_FOUND);
    assert_eq!(reply.json()["error"]["code"], "not_found");
    let reply = Call::get("/v1/network")
        .method(Method::DELETE)
        .send(&app)
        .await;
    assert_eq!(reply.status, StatusCode::METHOD_NOT_ALLOWED);
    assert_eq!(reply.json()["error"]["code"], "method_not_allowed");
    assert!(reply.headers.contains_key("allow"));
}

/// A restarted control service starts again at version 0 while the nodes still run, say,
/// version 3: its next change must be newer than what they run (version 4), or the nodes would
/// ignore it while their telemetry (naming 3 >= 1) "acknowledged" it.
#[tokio::test(flavor = "multi_thread")]
async fn after_a_restart_new_versions_are_above_what_the_nodes_run() {
    let (app, nodes, _) = app(FakeNodes::new(7), None);
    for id in 1..=7 {
        let mut live = diffusion_control::NodeLive::new(id);
        live.alive = true;
        live.config_version = if id == 2 { 3 } else { 2 };
        nodes.set_live(live);
    }
    let reply = Call::patch("/v1/network", r#"{"mu": 0.25}"#)
        .without("authorization")
        .send(&app)
        .await;
    assert_eq!(reply.status, StatusCode::OK, "{}", reply.text);
    assert_eq!(reply.json()["version"], 4, "{}", reply.text);
    assert_eq!(reply.etag(), Some("\"4\""));
    let network = Call::get("/v1/network").send(&app).await.json();
    assert_eq!(network["version"], 4);
    assert_eq!(nodes.version_of(5), Some(4));
}

/// The resilient combination is a versioned setting: shown in `GET /v1/network`, switched on
/// and off at runtime, carried to the nodes in the wire configuration, and refused with a
/// clear error when a node could not keep a neighbour (node 1 of the paper graph has 2).
/// The wire form of the last version handed to the nodes, as a node decodes it.
fn last_sent(nodes: &FakeNodes) -> diffusion_proto::WireConfig {
    let sent = nodes
        .distributed()
        .last()
        .cloned()
        .expect("a version went out");
    diffusion_proto::WireConfig::try_from(diffusion_control::zenoh_nodes::to_proto(&sent))
        .expect("it decodes")
}

#[tokio::test(flavor = "multi_thread")]
async fn resilience_switches_at_runtime_and_bad_settings_are_refused() {
    let (app, nodes, state) = app(FakeNodes::new(7), Some(TOKEN));
    let start = Call::get("/v1/network").send(&app).await.json();
    assert_eq!(start["resilience"], json!({"exclude": 0, "window": 100}));

    let reply = Call::patch(
        "/v1/network",
        r#"{"resilience": {"exclude": 1, "window": 50}}"#,
    )
    .send(&app)
    .await;
    assert_eq!(reply.status, StatusCode::OK, "{}", reply.text);
    let now = Call::get("/v1/network").send(&app).await.json();
    assert_eq!(now["resilience"], json!({"exclude": 1, "window": 50}));
    let wire = last_sent(&nodes);
    assert_eq!(
        (wire.resilience.exclude, wire.resilience.window),
        (1, 50),
        "the nodes get it"
    );
    // the default window
    let reply = Call::patch("/v1/network", r#"{"resilience": {"exclude": 1}}"#)
        .send(&app)
        .await;
    assert_eq!(reply.status, StatusCode::OK, "{}", reply.text);
    assert_eq!(state.current().config.config().resilience.window, 100);

    for (body, want) in [
        (
            r#"{"resilience": {"exclude": 2}}"#,
            "resilience exclude = 2 leaves node 1 no neighbour to combine with (it has 2)",
        ),
        (
            r#"{"resilience": {"exclude": 1, "window": 0}}"#,
            "window must be at least 1",
        ),
        (
            r#"{"resilience": {"exclude": 1, "window": 5000}}"#,
            "resilience.window must be in 1..=4096",
        ),
        (
            r#"{"resilience": {"exclude": 1, "bogus": 1}}"#,
            "unknown field",
        ),
    ] {
        let reply = Call::patch("/v1/network", body).send(&app).await;
        assert!(
            reply.status.is_client_error(),
            "{body}: {} {}",
            reply.status,
            reply.text
        );
        assert!(reply.text.contains(want), "{body}: {}", reply.text);
    }
    assert_eq!(
        state.current().version,
        2,
        "a refused setting changes nothing"
    );

    let reply = Call::patch("/v1/network", r#"{"resilience": {"exclude": 0}}"#)
        .send(&app)
        .await;
    assert_eq!(reply.status, StatusCode::OK, "{}", reply.text);
    assert!(!state.current().config.config().resilience.is_on());
}

#[tokio::test(flavor = "multi_thread")]
async fn revocation_is_versioned_validated_and_shown() {
    let (app, nodes, state) = app(FakeNodes::new(7).never_ack(3), Some(TOKEN));
    let start = Call::get("/v1/network").send(&app).await.json();
    assert_eq!(start["revoked"], json!([]));

    // node 3 never acknowledges (it is the compromised one): revoked, it is not waited for
    let reply = Call::patch("/v1/network", r#"{"revoked": ["node-3", "sensor-2"]}"#)
        .send(&app)
        .await;
    assert_eq!(reply.status, StatusCode::OK, "{}", reply.text);
    let body = reply.json();
    assert_eq!(body["version"], 1);
    assert_eq!(body["outcome"]["revoked"], json!([3]), "{body}");
    assert_eq!(body["outcome"]["pending"], json!([]), "{body}");
    assert_eq!(body["network"]["revoked"], json!(["node-3", "sensor-2"]));
    let node3 = Call::get("/v1/nodes/3").send(&app).await.json();
    assert_eq!(node3["revoked"], true, "{node3}");
    assert!(
        node3["live"].is_null(),
        "a revoked node's telemetry is not shown: {node3}"
    );
    let node1 = Call::get("/v1/nodes/1").send(&app).await.json();
    assert_eq!(node1["revoked"], false);
    // the nodes get it
    let wire = last_sent(&nodes);
    assert_eq!(wire.revoked, ["node-3", "sensor-2"]);
    assert_eq!(wire.revoked_nodes(), [2]);

    for (body, code, want) in [
        // nodes 2 and 3 are all of node 1's neighbours
        (
            r#"{"revoked": ["node-2", "node-3"]}"#,
            "invalid_revoked",
            "leaves node 1 with no neighbour to cooperate with (its neighbours are [2, 3])",
        ),
        (
            r#"{"revoked": ["node-8"]}"#,
            "invalid_revoked",
            "`node-8` is not an identity of this network",
        ),
        (
            r#"{"revoked": ["control"]}"#,
            "invalid_revoked",
            "cannot revoke itself",
        ),
        (
            r#"{"revoked": ["router-a"]}"#,
            "invalid_revoked",
            "a router cannot be revoked here",
        ),
        (
            r#"{"revoked": ["Node-3\n"]}"#,
            "invalid_revoked",
            "is not an identity of this network",
        ),
        (r#"{"revoked": "node-3"}"#, "", "invalid type"),
    ] {
        let reply = Call::patch("/v1/network", body).send(&app).await;
        assert!(
            reply.status.is_client_error(),
            "{body}: {} {}",
            reply.status,
            reply.text
        );
        assert!(reply.text.contains(want), "{body}: {}", reply.text);
        assert!(reply.text.contains(code), "{body}: {}", reply.text);
    }
    assert_eq!(state.current().version, 1, "a refused set changes nothing");

    // the whole set each time: another change keeps it, [] takes every one back
    let reply = Call::patch("/v1/network", r#"{"mu": 0.2}"#)
        .send(&app)
        .await;
    assert_eq!(reply.status, StatusCode::OK, "{}", reply.text);
    assert_eq!(
        reply.json()["network"]["revoked"],
        json!(["node-3", "sensor-2"])
    );
    let reply = Call::patch("/v1/network", r#"{"revoked": []}"#)
        .send(&app)
        .await;
    // node 3 is waited for again, and never acknowledges
    assert_eq!(reply.status, StatusCode::GATEWAY_TIMEOUT, "{}", reply.text);
    assert_eq!(state.current().config.config().revoked.len(), 0);
}
