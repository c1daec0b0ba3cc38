//! Bad requests: each is a 4xx with our JSON error shape and a message that says what was
//! wrong, and none of them changes anything (version 0, nothing distributed).

use crate::common::{Call, FakeNodes, TOKEN, app, version};
use axum::http::{Method, StatusCode};
use serde_json::json;

struct Case {
    name: &'static str,
    call: Call,
    status: StatusCode,
    code: &'static str,
    /// Must appear in the message.
    says: &'static str,
}

fn case(
    name: &'static str,
    call: Call,
    status: u16,
    code: &'static str,
    says: &'static str,
) -> Case {
    Case {
        name,
        call,
        status: StatusCode::from_u16(status).expect("a status"),
        code,
        says,
    }
}

fn net(body: &str) -> Call {
    Call::patch("/v1/network", body)
}

/// The 7x7 identity with row 1 replaced.
fn matrix_with_row1(row: [f64; 7]) -> String {
    let mut rows: Vec<Vec<f64>> = (0..7)
        .map(|i| (0..7).map(|k| if i == k { 1.0 } else { 0.0 }).collect())
        .collect();
    rows[0] = row.to_vec();
    json!({"combination": {"rule": "matrix", "rows": rows}}).to_string()
}

#[rustfmt::skip]
fn cases() -> Vec<Case> {
    let ragged = {
        let mut rows: Vec<Vec<f64>> = (0..7)
            .map(|i| (0..7).map(|k| if i == k { 1.0 } else { 0.0 }).collect())
            .collect();
        rows[1].pop();
        json!({"combination": {"rule": "matrix", "rows": rows}}).to_string()
    };
    let huge = format!("{}{{\"mu\": 0.2}}", " ".repeat(70_000));
    vec![
        // body syntax and shape
        case("malformed JSON", net(r#"{"mu": 0.2"#), 400, "malformed_json", "EOF"),
        case("not JSON", net("mu=0.2"), 400, "malformed_json", "expected value"),
        case("number out of range (1e400)", net(r#"{"mu": 1e400}"#), 400, "malformed_json", "out of range"),
        case("mu of the wrong type", net(r#"{"mu": "fast"}"#), 422, "invalid_body", "a number (for every node) or an array"),
        case("mu a boolean", net(r#"{"mu": true}"#), 422, "invalid_body", "mu"),
        case("mu array with a string", net(r#"{"mu": [0.1, "x", 0.1, 0.1, 0.1, 0.1, 0.1]}"#), 422, "invalid_body", "mu"),
        case("scheme of the wrong type", net(r#"{"scheme": "full"}"#), 422, "invalid_body", "scheme"),
        case("body is null", net("null"), 422, "invalid_body", "invalid type: null"),
        case("body is an array", net("[]"), 422, "invalid_body", "expected a JSON object"),
        case("scheme as an array", net(r#"{"scheme": ["full"]}"#), 422, "invalid_body", "expected a JSON object"),
        case("combination as an array", net(r#"{"combination": ["uniform"]}"#), 422, "invalid_body", "expected a JSON object"),
        case("mu null and nothing else", net(r#"{"mu": null}"#), 422, "empty_patch", "changes nothing"),
        case("unknown field", net(r#"{"mu": 0.2, "speed": 1}"#), 422, "invalid_body", "unknown field `speed`"),
        case("unknown field in scheme", net(r#"{"scheme": {"name": "full", "rank": 2}}"#), 422, "invalid_body", "unknown field `rank`"),
        case("unknown scheme name", net(r#"{"scheme": {"name": "half"}}"#), 422, "invalid_body", "unknown variant `half`"),
        case("unknown combination rule", net(r#"{"combination": {"rule": "random"}}"#), 422, "invalid_body", "unknown variant `random`"),
        case("unknown field in a rule", net(r#"{"combination": {"rule": "uniform", "alpha": 0.5}}"#), 422, "invalid_body", "unknown field `alpha`"),
        case("negative r", net(r#"{"scheme": {"name": "reduced-dim", "r": -1}}"#), 422, "invalid_body", "r"),
        case("negative bits", net(r#"{"scheme": {"name": "quantized-differential", "bits": -2}}"#), 422, "invalid_body", "bits"),
        case("fractional coords", net(r#"{"scheme": {"name": "partial-diffusion", "coords": 1.5}}"#), 422, "invalid_body", "coords"),
        case("batch as a string", net(r#"{"scheme": {"name": "batched-single-bit", "batch": "4"}}"#), 422, "invalid_body", "batch"),
        case("empty patch", net("{}"), 422, "empty_patch", "changes nothing"),
        // meaning
        case("reduced-dim without r", net(r#"{"scheme": {"name": "reduced-dim"}}"#), 422, "invalid_config", "reduced-dim r"),
        case("r on full", net(r#"{"scheme": {"name": "full", "r": 2}}"#), 422, "invalid_config", "only reduced-dim takes r"),
        case("r > m", net(r#"{"scheme": {"name": "reduced-dim", "r": 7}}"#), 422, "invalid_config", "must be in 1..=6"),
        case("r = 0", net(r#"{"scheme": {"name": "reduced-dim", "r": 0}}"#), 422, "invalid_config", "r = 0 must be in 1..=6"),
        case("bits = 1", net(r#"{"scheme": {"name": "quantized-differential", "bits": 1}}"#), 422, "invalid_config", "quantized-differential bits must be in 2..=16, got 1"),
        case("bits = 17", net(r#"{"scheme": {"name": "quantized-differential", "bits": 17}}"#), 422, "invalid_config", "quantized-differential bits must be in 2..=16, got 17"),
        case("huge bits", net(r#"{"scheme": {"name": "quantized-differential", "bits": 18446744073709551615}}"#), 422, "invalid_config", "must be in 2..=16"),
        case("coords = 0", net(r#"{"scheme": {"name": "partial-diffusion", "coords": 0}}"#), 422, "invalid_config", "partial-diffusion coords must be in 1..=m (the dimension), got 0"),
        case("coords > m", net(r#"{"scheme": {"name": "partial-diffusion", "coords": 7}}"#), 422, "invalid_config", "partial-diffusion coords must be in 1..=m (the dimension), got 7"),
        case("batch = 0", net(r#"{"scheme": {"name": "batched-single-bit", "batch": 0}}"#), 422, "invalid_config", "batched-single-bit batch must be in 1..=1024, got 0"),
        case("batch = 2000", net(r#"{"scheme": {"name": "batched-single-bit", "batch": 2000}}"#), 422, "invalid_config", "batched-single-bit batch must be in 1..=1024, got 2000"),
        case("bits on full", net(r#"{"scheme": {"name": "full", "bits": 2}}"#), 422, "invalid_config", "bits of scheme full must be absent (only quantized-differential takes bits)"),
        case("coords on adaptive-single-bit", net(r#"{"scheme": {"name": "adaptive-single-bit", "coords": 1}}"#), 422, "invalid_config", "only partial-diffusion takes coords"),
        case("batch on single-bit-sign", net(r#"{"scheme": {"name": "single-bit-sign", "batch": 4}}"#), 422, "invalid_config", "only batched-single-bit takes batch"),
        case("r on partial-diffusion", net(r#"{"scheme": {"name": "partial-diffusion", "coords": 1, "r": 1}}"#), 422, "invalid_config", "r of scheme partial-diffusion must be absent (only reduced-dim takes r)"),
        case("r instead of coords", net(r#"{"scheme": {"name": "partial-diffusion", "r": 1}}"#), 422, "invalid_config", "partial-diffusion coords must be given"),
        case("bits on reduced-dim", net(r#"{"scheme": {"name": "reduced-dim", "r": 2, "bits": 2}}"#), 422, "invalid_config", "only quantized-differential takes bits"),
        case("quantized-differential without bits", net(r#"{"scheme": {"name": "quantized-differential"}}"#), 422, "invalid_config", "quantized-differential bits must be given"),
        case("partial-diffusion without coords", net(r#"{"scheme": {"name": "partial-diffusion"}}"#), 422, "invalid_config", "partial-diffusion coords must be given"),
        case("batched-single-bit without batch", net(r#"{"scheme": {"name": "batched-single-bit"}}"#), 422, "invalid_config", "batched-single-bit batch must be given"),
        case("a good level with an unstable mu", net(r#"{"scheme": {"name": "quantized-differential", "bits": 4}, "mu": 4}"#), 422, "mean_square_unstable", "quantized-differential-b4 would be unstable in the mean square"),
        case("negative mu", net(r#"{"mu": -0.1}"#), 422, "invalid_config", "mu of node 1 must be positive and finite"),
        case("zero sigma", net(r#"{"sigma": 0}"#), 422, "invalid_config", "sigma of node 1 must be positive"),
        case("negative sigma of one node", net(r#"{"sigma": [1, 1, 1, -2, 1, 1, 1]}"#), 422, "invalid_config", "sigma of node 4"),
        case("mu array of the wrong length", net(r#"{"mu": [0.1, 0.2]}"#), 422, "invalid_config", "mu has 2 entries, expected 7"),
        case("zero projection std", net(r#"{"projection_std": 0}"#), 422, "invalid_config", "projection_std must be positive"),
        case("metropolis alpha > 1", net(r#"{"combination": {"rule": "scaled-metropolis", "alpha": 2}}"#), 422, "invalid_config", "alpha must be in (0, 1]"),
        case("non-stochastic matrix", net(&matrix_with_row1([0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])), 422, "invalid_config", "row 1 sums to 0.5, not 1"),
        case("negative weight", net(&matrix_with_row1([1.5, -0.5, 0.0, 0.0, 0.0, 0.0, 0.0])), 422, "invalid_config", "(1,2) = -0.5 is negative"),
        case("weight outside the graph", net(&matrix_with_row1([0.5, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0])), 422, "invalid_config", "(1,4) = 0.5 links nodes that are not neighbours"),
        case("matrix of the wrong size", net(r#"{"combination": {"rule": "matrix", "rows": [[1,0,0],[0,1,0],[0,0,1]]}}"#), 422, "invalid_config", "has 3 entries, expected 7"),
        case("ragged matrix", net(&ragged), 422, "invalid_config", "row 2 has 6 entries, expected 7"),
        case("unstable mu (1 - 25 * 0.1 = -1.5)", net(r#"{"mu": 25}"#), 422, "mean_unstable", "spectral radius 1.5"),
        case("unstable sigma for reduced-dim", net(r#"{"scheme": {"name": "reduced-dim", "r": 2}, "sigma": 2.5}"#), 422, "mean_unstable", "max_k |1 - sigma_k| = 1.5"),
        case("mean-stable but mean-square-unstable mu", net(r#"{"mu": 4}"#), 422, "mean_square_unstable", "unstable in the mean square"),
        case("tiny mu does not adapt", net(r#"{"mu": 1e-300}"#), 422, "mean_unstable", "spectral radius 1"),
        // nodes
        case("unknown node", Call::patch("/v1/nodes/8", r#"{"mu": 0.1}"#), 404, "unknown_node", "node ids are 1..=7"),
        case("node 0", Call::patch("/v1/nodes/0", r#"{"mu": 0.1}"#), 404, "unknown_node", "there is no node 0"),
        case("node id not a number", Call::patch("/v1/nodes/abc", r#"{"mu": 0.1}"#), 400, "bad_node_id", "got `abc`"),
        case("GET a negative node", Call::get("/v1/nodes/-1"), 400, "bad_node_id", "1..=7"),
        case("GET a huge node", Call::get("/v1/nodes/99999999999999999999999"), 400, "bad_node_id", "1..=7"),
        case("per-node scheme", Call::patch("/v1/nodes/2", r#"{"scheme": {"name": "single-bit-sign"}}"#), 422, "scheme_is_network_wide", "the scheme is network-wide"),
        case("per-node new scheme", Call::patch("/v1/nodes/2", r#"{"scheme": {"name": "partial-diffusion", "coords": 2}}"#), 422, "scheme_is_network_wide", "node 2 cannot run partial-diffusion-c2"),
        case("per-node bits on full", Call::patch("/v1/nodes/2", r#"{"scheme": {"name": "full", "bits": 3}}"#), 422, "invalid_config", "only quantized-differential takes bits"),
        case("unknown node field", Call::patch("/v1/nodes/2", r#"{"r": 2}"#), 422, "invalid_body", "unknown field `r`"),
        case("unstable mu on one node", Call::patch("/v1/nodes/1", r#"{"mu": 25}"#), 422, "mean_unstable", "spectral radius"),
        case("mu = 5 on one node (fuzzing found it: MSD +1200 dB)", Call::patch("/v1/nodes/1", r#"{"mu": 5}"#), 422, "mean_square_unstable", "node(s) 1 (mu 5)"),
        case("node sigma negative", Call::patch("/v1/nodes/5", r#"{"sigma": -1}"#), 422, "invalid_config", "sigma of node 5"),
        case("empty node patch", Call::patch("/v1/nodes/5", "{}"), 422, "empty_patch", "changes nothing"),
        // authentication (checked before anything else)
        case("missing token", net(r#"{"mu": 0.2}"#).without("authorization"), 401, "unauthorized", "Authorization: Bearer"),
        case("wrong token", net(r#"{"mu": 0.2}"#).header("authorization", "Bearer s3cret-tokeN"), 401, "unauthorized", "not the right one"),
        case("token prefix", net(r#"{"mu": 0.2}"#).header("authorization", "Bearer s3cret"), 401, "unauthorized", "not the right one"),
        case("wrong auth scheme", net(r#"{"mu": 0.2}"#).header("authorization", &format!("Basic {TOKEN}")), 401, "unauthorized", "Bearer <token>"),
        case("missing token on a bad body", net("{").without("authorization"), 401, "unauthorized", "Bearer"),
        case("missing token on a node", Call::patch("/v1/nodes/1", r#"{"mu": 0.2}"#).without("authorization"), 401, "unauthorized", "Bearer"),
        // preconditions
        case("stale If-Match", net(r#"{"mu": 0.2}"#).header("if-match", "\"7\""), 409, "version_conflict", "current version is 0"),
        case("malformed If-Match (unquoted)", net(r#"{"mu": 0.2}"#).header("if-match", "0"), 400, "bad_if_match", "got `0`"),
        case("weak If-Match", net(r#"{"mu": 0.2}"#).header("if-match", "W/\"0\""), 400, "bad_if_match", "quoted versions"),
        case("empty If-Match", net(r#"{"mu": 0.2}"#).header("if-match", ""), 400, "bad_if_match", "If-Match"),
        // content type, size, routes
        case("wrong content type", net(r#"{"mu": 0.2}"#).header("content-type", "text/plain"), 415, "unsupported_media_type", "application/json"),
        case("no content type", net(r#"{"mu": 0.2}"#).without("content-type"), 415, "unsupported_media_type", "Content-Type"),
        case("body too large", net(&huge), 413, "payload_too_large", "too large"),
        case("unknown route", Call::get("/v1/networks"), 404, "not_found", "/v1/networks"),
        case("PUT instead of PATCH", net(r#"{"mu": 0.2}"#).method(Method::PUT), 405, "method_not_allowed", "does not support PUT"),
        case("PATCH on analysis", Call::patch("/v1/analysis", r#"{"mu": 0.2}"#), 405, "method_not_allowed", "does not support PATCH"),
    ]
}

#[tokio::test(flavor = "multi_thread")]
async fn every_bad_request_is_a_clear_4xx_that_changes_nothing() {
    let (app, nodes, _) = app(FakeNodes::new(7), Some(TOKEN));
    let before = crate::common::Call::get("/v1/network")
        .send(&app)
        .await
        .text;
    let cases = cases();
    let mut names = std::collections::BTreeSet::new();
    for case in cases {
        assert!(names.insert(case.name), "duplicate case {}", case.name);
        let reply = case.call.send(&app).await;
        assert_eq!(reply.status, case.status, "{}: {}", case.name, reply.text);
        assert!(
            reply.content_type().starts_with("application/json"),
            "{}: content type {}",
            case.name,
            reply.content_type()
        );
        let body = reply.json();
        let error = &body["error"];
        assert_eq!(error["code"], case.code, "{}: {}", case.name, reply.text);
        let message = error["message"].as_str().unwrap_or_default();
        assert!(
            message.contains(case.says),
            "{}: message {message:?} does not say {:?}",
            case.name,
            case.says
        );
        assert_eq!(version(&app).await, 0, "{} changed the version", case.name);
    }
    assert!(names.len() >= 50, "{} cases", names.len());
    assert_eq!(Call::get("/v1/network").send(&app).await.text, before);
    assert!(nodes.distributed().is_empty(), "something was distributed");
    for id in 1..=7 {
        assert_eq!(nodes.version_of(id), Some(0));
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn a_refusal_after_a_change_keeps_that_change() {
    let (app, _, state) = app(FakeNodes::new(7), Some(TOKEN));
    let ok = net(r#"{"scheme": {"name": "reduced-dim", "r": 3}}"#)
        .send(&app)
        .await;
    assert_eq!(ok.status, StatusCode::OK);
    let before = Call::get("/v1/network").send(&app).await.text;
    let bad = net(r#"{"scheme": {"name": "reduced-dim", "r": 2}, "mu": 25}"#)
        .send(&app)
        .await;
    assert_eq!(bad.status, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(Call::get("/v1/network").send(&app).await.text, before);
    assert_eq!(state.current().version, 1);
    let analysis = Call::get("/v1/analysis").send(&app).await.json();
    assert_eq!(analysis["scheme"], json!({"name": "reduced-dim", "r": 3}));
}

#[tokio::test(flavor = "multi_thread")]
async fn a_bad_level_after_a_switch_keeps_the_switch() {
    let (app, nodes, state) = app(FakeNodes::new(7), Some(TOKEN));
    let ok = net(r#"{"scheme": {"name": "quantized-differential", "bits": 2}}"#)
        .send(&app)
        .await;
    assert_eq!(ok.status, StatusCode::OK, "{}", ok.text);
    let before = Call::get("/v1/network").send(&app).await.text;
    for (body, says) in [
        (
            r#"{"scheme": {"name": "quantized-differential", "bits": 17}}"#,
            "quantized-differential bits must be in 2..=16, got 17",
        ),
        (
            r#"{"scheme": {"name": "quantized-differential"}, "mu": 0.2}"#,
            "quantized-differential bits must be given",
        ),
        (
            r#"{"scheme": {"name": "quantized-differential", "bits": 3, "coords": 1}}"#,
            "only partial-diffusion takes coords",
        ),
    ] {
        let bad = net(body).send(&app).await;
        assert_eq!(bad.status, StatusCode::UNPROCESSABLE_ENTITY, "{body}");
        let message = bad.json()["error"]["message"].as_str().unwrap().to_string();
        assert!(message.contains(says), "{body}: {message}");
        assert_eq!(Call::get("/v1/network").send(&app).await.text, before);
        assert_eq!(state.current().version, 1);
    }
    // a node may restate the network's scheme with its level, not another level
    let same = Call::patch(
        "/v1/nodes/3",
        r#"{"scheme": {"name": "quantized-differential", "bits": 2}, "mu": 0.25}"#,
    )
    .send(&app)
    .await;
    assert_eq!(same.status, StatusCode::OK, "{}", same.text);
    let other = Call::patch(
        "/v1/nodes/3",
        r#"{"scheme": {"name": "quantized-differential", "bits": 4}}"#,
    )
    .send(&app)
    .await;
    assert_eq!(other.status, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(other.json()["error"]["code"], "scheme_is_network_wide");
    assert_eq!(state.current().version, 2);
    let versions: Vec<u64> = nodes.distributed().iter().map(|v| v.version).collect();
    assert_eq!(versions, vec![1, 2]);
}
