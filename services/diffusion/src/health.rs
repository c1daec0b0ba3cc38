//! `diffusion node --health ADDR`: a node's health endpoint, for container health checks and
//! load balancers. It reads the node's in-process [`Progress`] (updated by the node's loop every
//! iteration; nothing read back over zenoh, where an ACL or a forger on the telemetry key
//! could make it say anything) and serves `GET /healthz`: 200 with the latest iteration, MSD
//! and configuration version while the node iterates, 503 when it has not iterated for
//! `STALE` (stuck, or waiting for its neighbours). The server bounds its connections like the
//! control API's ([`diffusion_control::http`]).

use std::sync::Arc;
use std::time::Duration;

use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use axum::routing::get;
use diffusion_control::{ServeOptions, ServeStats, serve_bounded};
use diffusion_node::Progress;
use serde::Serialize;
use tokio_util::sync::CancellationToken;

/// A node that has not iterated for this long is unhealthy.
pub const STALE: Duration = Duration::from_secs(5);

/// The body of `GET /healthz`.
#[derive(Debug, Serialize)]
pub struct Health {
    pub id: usize,
    /// `ok` or `stale`.
    pub status: &'static str,
    pub iteration: u64,
    pub msd: Option<f64>,
    pub config_version: u64,
    pub seconds_since_last_iteration: Option<f64>,
}

async fn healthz(
    State((progress, id)): State<(Arc<Progress>, usize)>,
) -> (StatusCode, Json<Health>) {
    let p = progress.get();
    let age = p.at.map(|t| t.elapsed());
    let healthy = age.is_some_and(|a| a < STALE);
    let body = Health {
        id,
        status: if healthy { "ok" } else { "stale" },
        iteration: p.iteration,
        msd: p.msd,
        config_version: p.config_version,
        seconds_since_last_iteration: age.map(|a| a.as_secs_f64()),
    };
    let status = if healthy {
        StatusCode::OK
    } else {
        StatusCode::SERVICE_UNAVAILABLE
    };
    (status, Json(body))
}

/// Serves node `id`'s (1-based) health from `progress` on `listener` until `shutdown`.
pub async fn serve(
    progress: Arc<Progress>,
    id: usize,
    listener: tokio::net::TcpListener,
    shutdown: CancellationToken,
) -> anyhow::Result<()> {
    let app = axum::Router::new()
        .route("/healthz", get(healthz))
        .with_state((progress, id));
    let options = ServeOptions {
        max_connections: 32,
        ..ServeOptions::default()
    };
    serve_bounded(
        listener,
        app,
        options,
        Arc::new(ServeStats::default()),
        shutdown,
    )
    .await?;
    Ok(())
}
