//! `GET /openapi.json`: the API described by utoipa from the handlers and types themselves,
//! so the document cannot drift from the code (a test checks it lists every route).

use std::sync::LazyLock;

use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
use utoipa::{Modify, OpenApi};

use crate::api;

#[derive(OpenApi)]
#[openapi(
    info(
        title = "diffusion-net control API",
        description = "Validated, versioned runtime configuration of a diffusion network: scheme and compression level, step sizes, combination weights. Errors are `{\"error\": {\"code\", \"message\"}}`; changes need `Authorization: Bearer <token>` when the service has a token."
    ),
    paths(
        api::get_network,
        api::get_matrix,
        api::patch_network,
        api::get_node,
        api::patch_node,
        api::get_analysis,
        api::healthz,
        api::get_metrics,
        api::get_openapi,
    ),
    modifiers(&BearerAuth),
    tags(
        (name = "network", description = "The whole network's configuration"),
        (name = "nodes", description = "One node's settings and live state"),
        (name = "service", description = "Health, metrics, this document"),
    )
)]
pub struct ApiDoc;

struct BearerAuth;

impl Modify for BearerAuth {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "bearer",
            SecurityScheme::Http(HttpBuilder::new().scheme(HttpAuthScheme::Bearer).build()),
        );
    }
}

/// The document as JSON (rendered once).
pub fn json() -> String {
    static JSON: LazyLock<String> = LazyLock::new(|| {
        ApiDoc::openapi()
            .to_json()
            .unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
    });
    JSON.clone()
}
