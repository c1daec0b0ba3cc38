//! The REST routes (docs/contract.md, docs/api.md), the middleware stack and [`serve`].
//!
//! Handlers are thin: they read the current version or call [`ControlState::change`], and turn
//! the result into a view. Everything that can go wrong with a request is an [`ApiError`], so
//! no handler unwraps user input.

use axum::Router;
use axum::extract::{DefaultBodyLimit, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use std::sync::Arc;

use tokio::net::TcpListener;
use tokio_util::sync::CancellationToken;
use tower_http::timeout::TimeoutLayer;
use tower_http::trace::TraceLayer;

use crate::config::{Combination, NetworkPatch, NodePatch};
use crate::error::{ApiError, ErrorBody, json_errors};
use crate::extract::{ApiJson, Authorized, IfMatch, NodeIndex, etag};
use crate::http::{ServeOptions, ServeStats, serve_bounded};
use crate::metrics;
use crate::openapi;
use crate::state::{Change, ControlState};
use crate::views::{AnalysisView, ChangeView, HealthView, NetworkView, NodeView};

/// Smallest request-body limit; larger networks get room for their `N x N` matrix.
const MIN_BODY_LIMIT: usize = 64 * 1024;

/// The API as a router with every layer, for [`serve`] and for in-process tests.
pub fn router(state: ControlState) -> Router {
    let n = state.node_count();
    // ~32 bytes per matrix entry in JSON, twice over for the other fields and whitespace.
    let body_limit = MIN_BODY_LIMIT.max(n.saturating_mul(n).saturating_mul(64));
    let request_timeout = state.options().request_timeout;
    Router::new()
        .route("/v1/network", get(get_network).patch(patch_network))
        .route("/v1/network/matrix", get(get_matrix))
        .route("/v1/nodes/{k}", get(get_node).patch(patch_node))
        .route("/v1/analysis", get(get_analysis))
        .route("/healthz", get(healthz))
        .route("/metrics", get(get_metrics))
        .route("/openapi.json", get(get_openapi))
        .layer(DefaultBodyLimit::max(body_limit))
        .with_state(state)
        .layer(TimeoutLayer::with_status_code(
            StatusCode::SERVICE_UNAVAILABLE,
            request_timeout,
        ))
        .layer(axum::middleware::from_fn(json_errors))
        .layer(TraceLayer::new_for_http())
}

/// Serves the API on `listener` until `shutdown` is cancelled, then finishes the requests in
/// flight (each bounded by the request timeout) and returns.
pub async fn serve(
    listener: TcpListener,
    state: ControlState,
    shutdown: CancellationToken,
) -> std::io::Result<()> {
    serve_with(listener, state, ServeOptions::default(), shutdown).await
}

/// [`serve`] with the connection bounds and TLS of `options` ([`crate::http`]).
pub async fn serve_with(
    listener: TcpListener,
    state: ControlState,
    options: ServeOptions,
    shutdown: CancellationToken,
) -> std::io::Result<()> {
    if let Ok(addr) = listener.local_addr() {
        let scheme = if options.tls.is_some() {
            "https"
        } else {
            "http"
        };
        tracing::info!(%addr, scheme, max_connections = options.max_connections, "control API listening");
    }
    let stats = Arc::new(ServeStats::default());
    serve_bounded(listener, router(state), options, stats, shutdown).await
}

fn with_etag(version: u64, body: impl IntoResponse) -> Response {
    ([(header::ETAG, etag(version))], body).into_response()
}

fn change_response(state: &ControlState, change: Change) -> Result<Response, ApiError> {
    let version = change.config.version;
    if !change.outcome.is_complete() {
        let secs = state.options().apply_timeout.as_secs_f64();
        return Err(ApiError::apply_timeout(version, change.outcome, secs));
    }
    let view = ChangeView {
        version,
        outcome: change.outcome,
        network: NetworkView::of(&change.config),
    };
    Ok(with_etag(version, axum::Json(view)))
}

/// The whole network's configuration.
#[utoipa::path(
    get,
    path = "/v1/network",
    tag = "network",
    responses(
        (status = 200, description = "The current configuration", body = NetworkView,
            headers(("ETag" = String, description = "The version, quoted: \"3\""))),
    )
)]
pub async fn get_network(State(state): State<ControlState>) -> Response {
    let current = state.current();
    with_etag(current.version, axum::Json(NetworkView::of(&current)))
}

/// The combination weights as the dense `N x N` matrix, in the form a PATCH's `combination`
/// takes (`GET /v1/network` gives them on the graph's links only: `N^2` values are 8 MB of
/// JSON at 1000 nodes).
#[utoipa::path(
    get,
    path = "/v1/network/matrix",
    tag = "network",
    responses(
        (status = 200, description = "{\"rule\": \"matrix\", \"rows\": [[...]]}, row i for node i", body = Combination,
            headers(("ETag" = String, description = "The version, quoted: \"3\""))),
    )
)]
pub async fn get_matrix(State(state): State<ControlState>) -> Response {
    let current = state.current();
    let rows = current
        .config
        .weights()
        .matrix()
        .row_iter()
        .map(|r| r.iter().copied().collect())
        .collect();
    with_etag(current.version, axum::Json(Combination::Matrix { rows }))
}

/// Changes the scheme, step sizes, projection std or combination of every node.
///
/// Returns once every live node applied the new version (200), or 504 naming the nodes that
/// did not within the apply timeout; the new version is accepted either way.
#[utoipa::path(
    patch,
    path = "/v1/network",
    tag = "network",
    request_body = NetworkPatch,
    params(IfMatchHeader),
    security((), ("bearer" = [])),
    responses(
        (status = 200, description = "Accepted and applied by every live node", body = ChangeView,
            headers(("ETag" = String, description = "The new version"))),
        (status = 400, description = "Malformed JSON or If-Match", body = ErrorBody),
        (status = 401, description = "Missing or wrong bearer token", body = ErrorBody),
        (status = 409, description = "If-Match names an old version", body = ErrorBody),
        (status = 413, description = "Body too large", body = ErrorBody),
        (status = 415, description = "Body is not JSON", body = ErrorBody),
        (status = 422, description = "Invalid or mean-unstable configuration", body = ErrorBody),
        (status = 503, description = "Not answered within the request timeout", body = ErrorBody),
        (status = 504, description = "Accepted, but some live nodes did not apply it in time", body = ErrorBody),
    )
)]
pub async fn patch_network(
    State(state): State<ControlState>,
    _: Authorized,
    IfMatch(expect): IfMatch,
    ApiJson(patch): ApiJson<NetworkPatch>,
) -> Result<Response, ApiError> {
    let change = state
        .change(expect, move |current| Ok(current.patched(&patch)?))
        .await?;
    change_response(&state, change)
}

/// One node's settings and live state.
#[utoipa::path(
    get,
    path = "/v1/nodes/{k}",
    tag = "nodes",
    params(NodePathParam),
    responses(
        (status = 200, description = "The node", body = NodeView,
            headers(("ETag" = String, description = "The network's version"))),
        (status = 400, description = "The id is not an integer", body = ErrorBody),
        (status = 404, description = "No such node", body = ErrorBody),
    )
)]
pub async fn get_node(State(state): State<ControlState>, node: NodeIndex) -> Response {
    let current = state.current();
    let live = state.nodes().live().into_iter().find(|l| l.id == node.id());
    with_etag(
        current.version,
        axum::Json(NodeView::of(&current, node.0, live)),
    )
}

/// Changes one node's `mu` or `sigma` (the scheme is network-wide).
#[utoipa::path(
    patch,
    path = "/v1/nodes/{k}",
    tag = "nodes",
    request_body = NodePatch,
    params(NodePathParam, IfMatchHeader),
    security((), ("bearer" = [])),
    responses(
        (status = 200, description = "Accepted and applied by every live node", body = ChangeView,
            headers(("ETag" = String, description = "The new version"))),
        (status = 400, description = "Malformed JSON, If-Match or node id", body = ErrorBody),
        (status = 401, description = "Missing or wrong bearer token", body = ErrorBody),
        (status = 404, description = "No such node", body = ErrorBody),
        (status = 409, description = "If-Match names an old version", body = ErrorBody),
        (status = 413, description = "Body too large", body = ErrorBody),
        (status = 415, description = "Body is not JSON", body = ErrorBody),
        (status = 422, description = "Invalid or mean-unstable configuration, or a per-node scheme", body = ErrorBody),
        (status = 503, description = "Not answered within the request timeout", body = ErrorBody),
        (status = 504, description = "Accepted, but some live nodes did not apply it in time", body = ErrorBody),
    )
)]
pub async fn patch_node(
    State(state): State<ControlState>,
    _: Authorized,
    node: NodeIndex,
    IfMatch(expect): IfMatch,
    ApiJson(patch): ApiJson<NodePatch>,
) -> Result<Response, ApiError> {
    let change = state
        .change(expect, move |current| {
            Ok(current.patched_node(node.0, &patch)?)
        })
        .await?;
    change_response(&state, change)
}

/// Mean stability and theoretical steady-state MSD of the current configuration.
#[utoipa::path(
    get,
    path = "/v1/analysis",
    tag = "network",
    responses((status = 200, description = "The analysis", body = AnalysisView))
)]
pub async fn get_analysis(State(state): State<ControlState>) -> Response {
    let current = state.current();
    with_etag(current.version, axum::Json(AnalysisView::of(&current)))
}

/// Liveness of the control service.
#[utoipa::path(
    get,
    path = "/healthz",
    tag = "service",
    responses(
        (status = 200, description = "The service is up", body = HealthView),
        (status = 503, description = "The service has no zenoh router link (it keeps retrying; `problems` says since when and why)", body = HealthView)
    )
)]
pub async fn healthz(State(state): State<ControlState>) -> (StatusCode, axum::Json<HealthView>) {
    let current = state.current();
    let live = trusted_live(&state, &current);
    let no_router = state
        .options()
        .router_link
        .as_ref()
        .and_then(|l| (l.0)().problem);
    let mut problems: Vec<String> = live
        .iter()
        .filter(|l| l.alive)
        .flat_map(|l| {
            l.problems
                .iter()
                .map(move |p| format!("node {}: {p}", l.id))
        })
        .collect();
    let status = match (&no_router, problems.is_empty()) {
        (Some(_), _) => "no-router",
        (None, true) => "ok",
        (None, false) => "degraded",
    };
    let code = if no_router.is_some() {
        StatusCode::SERVICE_UNAVAILABLE
    } else {
        StatusCode::OK
    };
    problems.extend(no_router);
    let view = HealthView {
        status: status.into(),
        problems,
        version: current.version,
        nodes: current.config.nodes(),
        nodes_alive: live.iter().filter(|l| l.alive).count(),
    };
    (code, axum::Json(view))
}

/// The live state of the nodes the current version does not revoke: what a revoked identity
/// reports is neither a problem of the network nor one of its figures.
fn trusted_live(
    state: &ControlState,
    current: &crate::config::Versioned<crate::validate::ValidConfig>,
) -> Vec<crate::nodes::NodeLive> {
    let revoked = &current.config.config().revoked;
    state
        .nodes()
        .live()
        .into_iter()
        .filter(|l| !revoked.contains(&format!("node-{}", l.id)))
        .collect()
}

/// Prometheus metrics: per-node MSD, bits, drops, resyncs, config version.
#[utoipa::path(
    get,
    path = "/metrics",
    tag = "service",
    responses((status = 200, description = "Prometheus text exposition format 0.0.4",
        body = String, content_type = "text/plain"))
)]
pub async fn get_metrics(State(state): State<ControlState>) -> Response {
    let current = state.current();
    let link = state.options().router_link.as_ref().map(|l| (l.0)());
    let text = metrics::render(
        current.version,
        current.config.nodes(),
        &trusted_live(&state, &current),
        link.as_ref(),
        state.options().own_certificate.as_ref(),
    );
    ([(header::CONTENT_TYPE, metrics::CONTENT_TYPE)], text).into_response()
}

/// This document.
#[utoipa::path(
    get,
    path = "/openapi.json",
    tag = "service",
    responses((status = 200, description = "The OpenAPI 3.1 description of this API",
        body = Object, content_type = "application/json"))
)]
pub async fn get_openapi() -> Response {
    (
        [(header::CONTENT_TYPE, "application/json")],
        openapi::json(),
    )
        .into_response()
}

/// `{k}` in `/v1/nodes/{k}`.
#[derive(utoipa::IntoParams)]
#[into_params(parameter_in = Path)]
#[allow(dead_code)]
struct NodePathParam {
    /// Node id, 1..=N.
    #[param(minimum = 1)]
    k: u64,
}

/// Optimistic concurrency.
#[derive(utoipa::IntoParams)]
#[into_params(parameter_in = Header)]
#[allow(dead_code)]
struct IfMatchHeader {
    /// `*` or the quoted version the change is meant for (the ETag of a GET), e.g. `"3"`;
    /// 409 if the current version differs.
    #[param(
        rename = "If-Match",
        required = false,
        value_type = String,
        pattern = r#"^\s*(\*|"[0-9]{1,19}"(\s*,\s*"[0-9]{1,19}")*)\s*$"#
    )]
    if_match: Option<String>,
}
