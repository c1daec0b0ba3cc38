//! Every error the API answers with, in one JSON shape:
//! `{"error": {"code": "...", "message": "..."}}` (plus `version`/`applied`/`pending`/`not_live`
//! on a distribution timeout).
//!
//! Handlers return [`ApiError`]; axum's own rejections (bad JSON, missing content type, bad
//! path) are converted by the extractors in `extract`, and whatever is left without a JSON
//! body (no route, wrong method, the timeout layer's answer) is rewritten by
//! [`json_errors`], so a client never has to parse two error formats.

use axum::Json;
use axum::extract::Request;
use axum::extract::rejection::JsonRejection;
use axum::http::{HeaderValue, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use utoipa::ToSchema;

use crate::config::PatchError;
use crate::nodes::ApplyOutcome;
use crate::validate::Invalid;
use diffusion_estimator::stability::StabilityError;

/// The error body.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct ErrorBody {
    pub error: ErrorDetail,
}

#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct ErrorDetail {
    /// A stable machine-readable code (`mean_unstable`, `version_conflict`, ...).
    pub code: String,
    /// One line for humans: what was wrong and what would be accepted.
    pub message: String,
    /// `apply_timeout`: the version that was accepted but not applied everywhere.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub version: Option<u64>,
    /// `apply_timeout`: the nodes that applied it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub applied: Option<Vec<usize>>,
    /// `apply_timeout`: the live nodes that did not apply it in time.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pending: Option<Vec<usize>>,
    /// `apply_timeout`: the nodes that were down (they fetch the config when they return).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub not_live: Option<Vec<usize>>,
}

/// An error response.
#[derive(Debug, Clone, PartialEq)]
pub struct ApiError {
    pub status: StatusCode,
    /// Boxed: errors travel in `Result`s on every path and should stay small.
    pub detail: Box<ErrorDetail>,
    /// The ETag of the current version, when the error leaves a new one in place (504).
    pub etag: Option<u64>,
}

impl ApiError {
    pub fn new(status: StatusCode, code: &str, message: impl Into<String>) -> Self {
        Self {
            status,
            detail: Box::new(ErrorDetail {
                code: code.to_string(),
                message: message.into(),
                version: None,
                applied: None,
                pending: None,
                not_live: None,
            }),
            etag: None,
        }
    }

    pub fn code(&self) -> &str {
        &self.detail.code
    }

    pub fn bad_request(code: &str, message: impl Into<String>) -> Self {
        Self::new(StatusCode::BAD_REQUEST, code, message)
    }

    pub fn unprocessable(code: &str, message: impl Into<String>) -> Self {
        Self::new(StatusCode::UNPROCESSABLE_ENTITY, code, message)
    }

    pub fn unavailable(code: &str, message: impl Into<String>) -> Self {
        Self::new(StatusCode::SERVICE_UNAVAILABLE, code, message)
    }

    pub fn internal(message: impl Into<String>) -> Self {
        Self::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", message)
    }

    /// A version accepted but not applied by every live node in time.
    pub fn apply_timeout(version: u64, outcome: ApplyOutcome, timeout_secs: f64) -> Self {
        let list = |ids: &[usize]| {
            ids.iter()
                .map(usize::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        };
        let mut e = Self::new(
            StatusCode::GATEWAY_TIMEOUT,
            "apply_timeout",
            format!(
                "version {version} was accepted, but node(s) {} did not apply it within {timeout_secs} s (applied by: {}); it stays the current version and they switch when they catch up",
                list(&outcome.pending),
                if outcome.applied.is_empty() {
                    "none".to_string()
                } else {
                    list(&outcome.applied)
                },
            ),
        );
        e.detail.version = Some(version);
        e.detail.applied = Some(outcome.applied);
        e.detail.pending = Some(outcome.pending);
        e.detail.not_live = Some(outcome.not_live);
        e.etag = Some(version);
        e
    }

    /// Maps axum's JSON rejection, keeping its message (serde's, with line and column).
    pub fn from_json_rejection(rejection: JsonRejection) -> Self {
        let status = rejection.status();
        let (code, prefix) = match &rejection {
            JsonRejection::JsonDataError(_) => ("invalid_body", ""),
            JsonRejection::JsonSyntaxError(_) => ("malformed_json", ""),
            JsonRejection::MissingJsonContentType(_) => (
                "unsupported_media_type",
                "send the body as JSON with `Content-Type: application/json`: ",
            ),
            _ if status == StatusCode::PAYLOAD_TOO_LARGE => {
                (code_of(status), "the request body is too large: ")
            }
            _ => (code_of(status), ""),
        };
        Self::new(status, code, format!("{prefix}{}", rejection.body_text()))
    }
}

impl From<Invalid> for ApiError {
    fn from(e: Invalid) -> Self {
        let code = match e {
            Invalid::Config(_) => "invalid_config",
            Invalid::Stability(StabilityError::Unstable { .. }) => "mean_unstable",
            Invalid::Stability(StabilityError::MeanSquareUnstable { .. }) => "mean_square_unstable",
            Invalid::Stability(StabilityError::Undecided { .. }) => "stability_undecided",
            Invalid::Revoked(_) => "invalid_revoked",
        };
        Self::unprocessable(code, e.to_string())
    }
}

impl From<PatchError> for ApiError {
    fn from(e: PatchError) -> Self {
        let code = match e {
            PatchError::Empty => "empty_patch",
            PatchError::Config(_) => "invalid_config",
            PatchError::SchemeIsNetworkWide { .. } => "scheme_is_network_wide",
        };
        Self::unprocessable(code, e.to_string())
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let unauthorized = self.status == StatusCode::UNAUTHORIZED;
        let etag = self.etag;
        let mut response = (
            self.status,
            Json(ErrorBody {
                error: *self.detail,
            }),
        )
            .into_response();
        let headers = response.headers_mut();
        if unauthorized {
            headers.insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
        }
        if let Some(version) = etag {
            headers.insert(header::ETAG, crate::extract::etag(version));
        }
        response
    }
}

/// The code of an error status without a more specific one.
fn code_of(status: StatusCode) -> &'static str {
    match status {
        StatusCode::BAD_REQUEST => "bad_request",
        StatusCode::UNAUTHORIZED => "unauthorized",
        StatusCode::NOT_FOUND => "not_found",
        StatusCode::METHOD_NOT_ALLOWED => "method_not_allowed",
        StatusCode::CONFLICT => "version_conflict",
        StatusCode::PAYLOAD_TOO_LARGE => "payload_too_large",
        StatusCode::UNSUPPORTED_MEDIA_TYPE => "unsupported_media_type",
        StatusCode::UNPROCESSABLE_ENTITY => "invalid_body",
        StatusCode::SERVICE_UNAVAILABLE => "request_timeout",
        StatusCode::GATEWAY_TIMEOUT => "apply_timeout",
        s if s.is_client_error() => "bad_request",
        _ => "internal",
    }
}

/// Middleware: an error response that is not JSON yet (axum's 404 and 405, the timeout
/// layer's 503, a body-limit 413) gets our JSON body with the same status and headers.
pub async fn json_errors(request: Request, next: Next) -> Response {
    let method = request.method().clone();
    let path = request.uri().path().to_string();
    let response = next.run(request).await;
    let status = response.status();
    let is_json = response
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("application/json"));
    if !(status.is_client_error() || status.is_server_error()) || is_json {
        return response;
    }
    let message = match status {
        StatusCode::NOT_FOUND => {
            format!("no such resource: {method} {path} (see /openapi.json for the routes)")
        }
        // (axum adds the Allow header outside this middleware, so it cannot be quoted here)
        StatusCode::METHOD_NOT_ALLOWED => {
            format!("{path} does not support {method} (the Allow header lists the methods it does)")
        }
        StatusCode::SERVICE_UNAVAILABLE => {
            format!("{method} {path} did not complete within the request timeout")
        }
        StatusCode::PAYLOAD_TOO_LARGE => "the request body is too large".to_string(),
        other => other
            .canonical_reason()
            .unwrap_or("request failed")
            .to_string(),
    };
    let (mut parts, _) = response.into_parts();
    let mut rewritten = ApiError::new(status, code_of(status), message).into_response();
    parts.headers.remove(header::CONTENT_TYPE);
    parts.headers.remove(header::CONTENT_LENGTH);
    for (name, value) in rewritten.headers() {
        parts.headers.insert(name.clone(), value.clone());
    }
    *rewritten.headers_mut() = parts.headers;
    rewritten
}
