//! Shared helpers: an API over [`FakeNodes`] on the paper network, and one-shot requests.

#![allow(dead_code)]

use std::sync::Arc;
use std::time::Duration;

use axum::Router;
use axum::body::Body;
use axum::http::{HeaderMap, Method, Request, StatusCode, header};
use diffusion_control::{ApiOptions, ControlState, router};
use diffusion_estimator::Scenario;
use serde_json::Value;
use tower::ServiceExt;

mod fake_nodes;
pub use fake_nodes::FakeNodes;

pub const TOKEN: &str = "s3cret-token";

/// The paper network (fig. 3 scenario) running `full` (scheme index 1), version 0.
pub fn app(nodes: FakeNodes, token: Option<&str>) -> (Router, Arc<FakeNodes>, ControlState) {
    let nodes = Arc::new(nodes);
    let options = ApiOptions {
        token: token.map(str::to_string),
        apply_timeout: Duration::from_millis(150),
        request_timeout: Duration::from_secs(10),
        state_file: None,
        ..ApiOptions::default()
    };
    let state = ControlState::from_scenario(
        Arc::new(Scenario::paper_fig3()),
        1,
        Arc::clone(&nodes) as Arc<dyn diffusion_control::Nodes>,
        options,
    )
    .expect("the paper scenario is a valid start");
    (router(state.clone()), nodes, state)
}

pub struct Reply {
    pub status: StatusCode,
    pub headers: HeaderMap,
    pub text: String,
}

impl Reply {
    pub fn json(&self) -> Value {
        serde_json::from_str(&self.text)
            .unwrap_or_else(|e| panic!("not JSON ({e}): {:?}", self.text))
    }

    pub fn etag(&self) -> Option<&str> {
        self.headers.get(header::ETAG).and_then(|v| v.to_str().ok())
    }

    pub fn content_type(&self) -> &str {
        self.headers
            .get(header::CONTENT_TYPE)
            .and_then(|v| v.to_str().ok())
            .unwrap_or("")
    }
}

/// A request builder with JSON defaults.
pub struct Call {
    pub method: Method,
    pub uri: String,
    pub headers: Vec<(String, String)>,
    pub body: Option<String>,
}

impl Call {
    pub fn get(uri: &str) -> Self {
        Self {
            method: Method::GET,
            uri: uri.into(),
            headers: Vec::new(),
            body: None,
        }
    }

    /// A PATCH with a JSON body and the right token.
    pub fn patch(uri: &str, body: &str) -> Self {
        Self {
            method: Method::PATCH,
            uri: uri.into(),
            headers: vec![
                ("content-type".into(), "application/json".into()),
                ("authorization".into(), format!("Bearer {TOKEN}")),
            ],
            body: Some(body.into()),
        }
    }

    pub fn method(mut self, method: Method) -> Self {
        self.method = method;
        self
    }

    pub fn header(mut self, name: &str, value: &str) -> Self {
        self.headers.retain(|(n, _)| !n.eq_ignore_ascii_case(name));
        self.headers.push((name.into(), value.into()));
        self
    }

    pub fn without(mut self, name: &str) -> Self {
        self.headers.retain(|(n, _)| !n.eq_ignore_ascii_case(name));
        self
    }

    pub async fn send(self, app: &Router) -> Reply {
        let mut request = Request::builder().method(self.method).uri(&self.uri);
        for (name, value) in &self.headers {
            request = request.header(name, value);
        }
        let request = request
            .body(self.body.map(Body::from).unwrap_or_else(Body::empty))
            .expect("a valid request");
        let response = app.clone().oneshot(request).await.expect("infallible");
        let status = response.status();
        let headers = response.headers().clone();
        let bytes = axum::body::to_bytes(response.into_body(), usize::MAX)
            .await
            .expect("a body");
        Reply {
            status,
            headers,
            text: String::from_utf8_lossy(&bytes).into_owned(),
        }
    }
}

/// The version `GET /v1/network` reports (and checks it agrees with the ETag).
pub async fn version(app: &Router) -> u64 {
    let reply = Call::get("/v1/network").send(app).await;
    assert_eq!(reply.status, StatusCode::OK);
    let version = reply.json()["version"].as_u64().expect("a version");
    assert_eq!(reply.etag(), Some(format!("\"{version}\"").as_str()));
    version
}
