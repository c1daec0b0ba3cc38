//! # diffusion-control
//!
//! The control API of a diffusion network (docs/contract.md, "The REST API"): it holds the network's runtime
//! configuration, validates every change before anything changes, versions it, and hands it to
//! the live nodes through the [`Nodes`] trait, answering only once they applied it (or naming
//! those that did not). It knows nothing of zenoh: the transport is whoever implements
//! [`Nodes`], so the API is tested in-process against an in-memory node set (the tests'
//! `FakeNodes`, in `tests/common/`, out of the library).
//!
//! | module | holds |
//! |---|---|
//! | [`config`] | [`NetworkConfig`], [`Versioned`], the JSON forms of schemes, rules and patches |
//! | [`validate`] | [`validate()`](validate::validate) → [`ValidConfig`]: shapes, ranges, weights, mean stability |
//! | [`nodes`] | the [`Nodes`] trait (distribute a version, read live state) |
//! | [`options`] | [`ApiOptions`] and the `[control]` file section [`ControlSection`] |
//! | [`state`] | [`ControlState`]: the current version and the one serialized path that changes it |
//! | [`state_file`] | [`StateFile`]: the version the service runs, on disk, loaded at start |
//! | [`api`] | the axum routes, layers and [`serve`] |
//! | [`extract`] | body, bearer token, `If-Match` and node-id extractors with JSON errors |
//! | [`error`] | [`ApiError`] and the `{"error": {"code", "message"}}` shape |
//! | [`views`] | response bodies |
//! | [`metrics`] | the Prometheus text rendering |
//! | [`openapi`] | the utoipa document behind `/openapi.json` |
//! | [`zenoh_nodes`] | [`ZenohNodes`], the zenoh implementation of [`Nodes`] (and its ack protocol), and [`serve_zenoh`] |
//!
//! ## The REST contract
//!
//! | route | does |
//! |---|---|
//! | `GET /v1/network` | the current config and its version (`ETag: "<version>"`) |
//! | `PATCH /v1/network` | `{"scheme": {"name", "r"}, "mu", "sigma", "projection_std", "combination", "telemetry_hz", "resilience"}`, all optional; `mu`/`sigma` a number or `N` numbers |
//! | `GET /v1/nodes/{k}` | node `k`'s `mu`, `sigma`, weights, neighbours and live state (ids 1..=N) |
//! | `PATCH /v1/nodes/{k}` | `{"mu", "sigma"}` of node `k` (`scheme` only if equal to the network's) |
//! | `GET /v1/analysis` | mean stability and theoretical MSD of the current config |
//! | `GET /healthz`, `GET /metrics`, `GET /openapi.json` | liveness, Prometheus text, the OpenAPI document |
//!
//! A change answers 200 with the new version once every live node applied it, or 504
//! (`apply_timeout`, naming the `pending` nodes) after the apply timeout; in both cases the new
//! version is accepted (see [`state`]). Errors are `{"error": {"code", "message"}}` with codes
//! `malformed_json`, `bad_if_match`, `bad_node_id`, `bad_request` (400), `unauthorized` (401),
//! `not_found`, `unknown_node` (404), `method_not_allowed` (405), `version_conflict` (409),
//! `payload_too_large` (413), `unsupported_media_type` (415), `invalid_body`, `invalid_config`,
//! `mean_unstable`, `mean_square_unstable`, `stability_undecided`, `empty_patch`,
//! `scheme_is_network_wide` (422), `request_timeout`, `analysis_timeout`, `state_unwritable`
//! (503), `apply_timeout` (504); a refusal changes nothing.
//!
//! Wiring it up:
//!
//! ```no_run
//! # use std::sync::Arc;
//! # use diffusion_control::{ApiOptions, serve, zenoh_state};
//! # async fn run() -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
//! let scenario = Arc::new(diffusion_estimator::Scenario::paper_fig3());
//! let session = zenoh::open(zenoh::Config::default()).await?;
//! // the nodes of network "paper" on that session, scheme 1 of the scenario at version 0
//! let (state, _nodes) = zenoh_state(&session, "paper", scenario, 1, ApiOptions::default()).await?;
//! let listener = tokio::net::TcpListener::bind("127.0.0.1:8080").await?;
//! serve(listener, state, tokio_util::sync::CancellationToken::new()).await?;
//! # Ok(()) }
//! ```

pub mod api;
pub mod config;
pub mod error;
pub mod extract;
pub mod http;
pub mod metrics;
pub mod nodes;
pub mod openapi;
pub mod options;
pub mod state;
pub mod state_file;
pub mod validate;
pub mod views;
pub mod zenoh_nodes;

pub use api::{router, serve, serve_with};
pub use config::{Combination, NetworkConfig, NetworkPatch, NodePatch, SchemeBody, Versioned};
pub use error::ApiError;
pub use http::{ServeOptions, ServeStats, serve_bounded};
pub use nodes::{ApplyFuture, ApplyOutcome, NodeLive, Nodes};
pub use options::{
    ApiOptions, CertificateExpiry, ControlSection, DEFAULT_LISTEN, RouterLinkHealth,
    RouterLinkProbe, TOKEN_ENV, token_from_env,
};
pub use state::{Change, ControlState, Expect, StartError};
pub use state_file::{StateFile, StateFileError};
pub use validate::{Invalid, ValidConfig};
pub use zenoh_nodes::{
    ServeError, ZenohNodes, ZenohNodesError, serve_zenoh, to_proto, zenoh_state,
};
