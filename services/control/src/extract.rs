//! Extractors that fail with [`ApiError`] instead of axum's plain-text rejections: the JSON
//! body, the bearer token, `If-Match` and the node id in the path.

use axum::Json;
use axum::extract::{FromRequest, FromRequestParts, Path, Request};
use axum::http::request::Parts;
use axum::http::{HeaderValue, StatusCode, header};
use serde::de::DeserializeOwned;
use subtle::ConstantTimeEq;

use crate::config::Object;
use crate::error::ApiError;
use crate::state::{ControlState, Expect};

/// The ETag of a version: `"<version>"` (strong).
pub fn etag(version: u64) -> HeaderValue {
    // Digits and quotes only: always a valid header value.
    HeaderValue::from_str(&format!("\"{version}\"")).unwrap_or(HeaderValue::from_static("\"\""))
}

/// A JSON object body (`Content-Type: application/json`), deserialized with our error shape.
#[derive(Debug, Clone)]
pub struct ApiJson<T>(pub T);

impl<S, T> FromRequest<S> for ApiJson<T>
where
    T: DeserializeOwned,
    S: Send + Sync,
{
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        match Json::<Object<T>>::from_request(req, state).await {
            Ok(Json(Object(value))) => Ok(Self(value)),
            Err(rejection) => Err(ApiError::from_json_rejection(rejection)),
        }
    }
}

/// Proof that the request may change things: the configured bearer token was presented (or
/// no token is configured). The comparison is constant-time in the token's content.
#[derive(Debug, Clone, Copy)]
pub struct Authorized;

impl FromRequestParts<ControlState> for Authorized {
    type Rejection = ApiError;

    async fn from_request_parts(
        parts: &mut Parts,
        state: &ControlState,
    ) -> Result<Self, Self::Rejection> {
        let Some(token) = state.options().token.as_deref() else {
            return Ok(Self);
        };
        let unauthorized =
            |message: &str| ApiError::new(StatusCode::UNAUTHORIZED, "unauthorized", message);
        let Some(value) = parts.headers.get(header::AUTHORIZATION) else {
            return Err(unauthorized(
                "changes need `Authorization: Bearer <token>` (the token the control service was started with)",
            ));
        };
        let presented = value
            .to_str()
            .ok()
            .and_then(|v| v.split_once(' '))
            .filter(|(scheme, _)| scheme.eq_ignore_ascii_case("bearer"))
            .map(|(_, t)| t.trim());
        let Some(presented) = presented else {
            return Err(unauthorized(
                "the Authorization header must be `Bearer <token>`",
            ));
        };
        if bool::from(presented.as_bytes().ct_eq(token.as_bytes())) {
            Ok(Self)
        } else {
            Err(unauthorized("the bearer token is not the right one"))
        }
    }
}

/// `If-Match`: absent or `*` match any version; otherwise a list of quoted versions, as
/// `GET` returns them in `ETag` (`If-Match: "3"`). Weak tags (`W/"3"`) never match under
/// `If-Match`'s strong comparison, so they are refused as malformed rather than silently failing.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IfMatch(pub Expect);

impl<S: Send + Sync> FromRequestParts<S> for IfMatch {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Self, Self::Rejection> {
        let mut versions = Vec::new();
        let mut any = false;
        let mut seen = false;
        for value in parts.headers.get_all(header::IF_MATCH) {
            seen = true;
            let text = value
                .to_str()
                .map_err(|_| malformed("(not visible ASCII)"))?;
            for tag in text.split(',').map(str::trim) {
                if tag == "*" {
                    any = true;
                    continue;
                }
                let version = tag
                    .strip_prefix('"')
                    .and_then(|t| t.strip_suffix('"'))
                    .filter(|t| !t.is_empty() && t.bytes().all(|b| b.is_ascii_digit()))
                    .and_then(|t| t.parse::<u64>().ok())
                    .ok_or_else(|| malformed(tag))?;
                versions.push(version);
            }
        }
        if !seen || any {
            return Ok(Self(Expect::Any));
        }
        if versions.is_empty() {
            return Err(malformed(""));
        }
        Ok(Self(Expect::OneOf(versions)))
    }
}

fn malformed(tag: &str) -> ApiError {
    ApiError::bad_request(
        "bad_if_match",
        format!(
            "If-Match must be `*` or quoted versions as in the ETag of GET /v1/network (e.g. If-Match: \"3\"), got `{tag}`"
        ),
    )
}

/// The `{k}` of `/v1/nodes/{k}` as a checked 0-based index (ids are 1..=N).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NodeIndex(pub usize);

impl NodeIndex {
    pub fn id(self) -> usize {
        self.0 + 1
    }
}

impl FromRequestParts<ControlState> for NodeIndex {
    type Rejection = ApiError;

    async fn from_request_parts(
        parts: &mut Parts,
        state: &ControlState,
    ) -> Result<Self, Self::Rejection> {
        let n = state.node_count();
        let Path(raw) = Path::<String>::from_request_parts(parts, state)
            .await
            .map_err(|e| ApiError::bad_request("bad_node_id", e.body_text()))?;
        let id: u64 = raw.trim().parse().map_err(|_| {
            ApiError::bad_request(
                "bad_node_id",
                format!("node id must be an integer in 1..={n}, got `{raw}`"),
            )
        })?;
        match usize::try_from(id) {
            Ok(id) if (1..=n).contains(&id) => Ok(Self(id - 1)),
            _ => Err(ApiError::new(
                StatusCode::NOT_FOUND,
                "unknown_node",
                format!("there is no node {id}: node ids are 1..={n}"),
            )),
        }
    }
}
