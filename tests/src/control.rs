//! The control service of a harness: on the observer's session (or, secured, its own),
//! declared before any node starts, its REST router answering in-process (`tower`'s `oneshot`:
//! the whole axum stack, extractors, layers, errors); stopped and started again as a crash or a
//! restart would.

use std::sync::Arc;

use axum::body::Body;
use axum::http::Request;
use diffusion_control::{ApiOptions, ControlState, ZenohNodes};
use tower::ServiceExt;
use zenoh::Session;

use crate::{Harness, HarnessConfig, HarnessError, Method, StatusCode};

/// The control service of a harness.
pub(crate) struct Control {
    state: ControlState,
    nodes: Arc<ZenohNodes>,
    router: axum::Router,
}

/// An answer of the control API: status, `ETag` and the JSON body (`Null` when not JSON).
#[derive(Debug, Clone)]
pub struct ApiResponse {
    pub status: StatusCode,
    pub etag: Option<String>,
    pub body: serde_json::Value,
    /// The body as text (for `/metrics`).
    pub text: String,
}

/// The control service of network `config.network` on `session`, its router in-process.
pub(crate) async fn open_control(
    session: &Session,
    config: &HarnessConfig,
    options: ApiOptions,
) -> Result<Control, HarnessError> {
    let options = ApiOptions {
        telemetry_hz: config.telemetry_hz,
        ..options
    };
    let (state, nodes) = diffusion_control::zenoh_state(
        session,
        &config.network,
        config.scenario.clone(),
        config.scheme,
        options,
    )
    .await
    .map_err(|e| HarnessError::Control(e.to_string()))?;
    let router = diffusion_control::router(state.clone());
    Ok(Control {
        state,
        nodes,
        router,
    })
}

impl Harness {
    fn control(&self) -> Result<&Control, HarnessError> {
        self.control
            .as_ref()
            .ok_or_else(|| HarnessError::Control("not started (HarnessConfig::control)".into()))
    }

    /// The control service's state (its current version).
    pub fn control_state(&self) -> Result<&ControlState, HarnessError> {
        Ok(&self.control()?.state)
    }

    /// The control service's view of the nodes (which version each acknowledged).
    pub fn control_nodes(&self) -> Result<&Arc<ZenohNodes>, HarnessError> {
        Ok(&self.control()?.nodes)
    }

    /// Stops the control service (what a crash or `docker compose restart control` does to
    /// it): its router, its `config` publisher and queryable and its subscribers go away; the
    /// nodes keep running what they run. Its state file, if any, stays.
    pub fn stop_control(&mut self) -> Result<(), HarnessError> {
        self.control()?;
        self.control = None;
        Ok(())
    }

    /// Starts the control service again with `options` (the same state file, another, or
    /// none), as a restarted `diffusion control` would, on the same session.
    pub async fn start_control(&mut self, options: ApiOptions) -> Result<(), HarnessError> {
        if self.control.is_some() {
            return Err(HarnessError::Control("already running".into()));
        }
        let session = match (&self.control_session, &self.observer) {
            (Some(s), _) | (None, Some(s)) => s,
            (None, None) => return Err(HarnessError::Control("harness stopped".into())),
        };
        self.control = Some(open_control(session, &self.config, options).await?);
        Ok(())
    }

    /// One request to the control API: `body` is sent as JSON; `headers` are added as given
    /// (e.g. `("if-match", "\"3\"")`, `("authorization", "Bearer …")`).
    pub async fn api(
        &self,
        method: Method,
        path: &str,
        body: Option<serde_json::Value>,
        headers: &[(&str, &str)],
    ) -> Result<ApiResponse, HarnessError> {
        let router = self.control()?.router.clone();
        let mut request = Request::builder().method(method).uri(path);
        for (name, value) in headers {
            request = request.header(*name, *value);
        }
        let request = match body {
            Some(json) => request
                .header("content-type", "application/json")
                .body(Body::from(json.to_string())),
            None => request.body(Body::empty()),
        }
        .map_err(|e| HarnessError::Control(format!("building the request: {e}")))?;
        let response = router
            .oneshot(request)
            .await
            .map_err(|e| HarnessError::Control(format!("the router failed: {e}")))?;
        let status = response.status();
        let etag = response
            .headers()
            .get("etag")
            .and_then(|v| v.to_str().ok())
            .map(str::to_string);
        let bytes = axum::body::to_bytes(response.into_body(), 16 << 20)
            .await
            .map_err(|e| HarnessError::Control(format!("reading the response: {e}")))?;
        let text = String::from_utf8_lossy(&bytes).into_owned();
        let body = serde_json::from_slice(&bytes).unwrap_or(serde_json::Value::Null);
        Ok(ApiResponse {
            status,
            etag,
            body,
            text,
        })
    }
}
