//! `diffusion node --health ADDR`: a node's health endpoint, for container health checks and
//! load balancers. It reads the node's in-process [`Progress`] (updated by the node's loop every
//! iteration; nothing read back over zenoh, where an ACL or a forger on the telemetry key
//! could make it say anything) and its router link, and serves `GET /healthz`: 200 with the
//! latest iteration, MSD and configuration version while the node iterates with a router, 503
//! when it has not iterated for `STALE` (stuck, or waiting for its neighbours) or has no
//! router link (`problem` says since when and why; the node keeps adapting alone meanwhile).
//! The server bounds its connections like the control API's ([`diffusion_control::http`]).

use std::sync::Arc;
use std::time::Duration;

use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use axum::routing::get;
use diffusion_control::{ServeOptions, ServeStats, serve_bounded};
use diffusion_node::Progress;
use diffusion_node::router_link::RouterLink;
use serde::Serialize;
use tokio_util::sync::CancellationToken;

/// A node that has not iterated for this long is unhealthy.
pub const STALE: Duration = Duration::from_secs(5);

/// What the endpoint reads: the node's progress, and its router link once the session is
/// open (a client's; never set for a peer).
#[derive(Clone)]
pub struct Sources {
    pub progress: Arc<Progress>,
    pub link: Arc<std::sync::OnceLock<Arc<RouterLink>>>,
    /// A client of the routers (its link is set once its session opens).
    pub client: bool,
}

/// The body of `GET /healthz`.
#[derive(Debug, Serialize)]
pub struct Health {
    pub id: usize,
    /// `ok`, `stale` or `no-router`.
    pub status: &'static str,
    /// Why it is not `ok`, when it is not.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub problem: Option<String>,
    /// Router links lost since the node started.
    pub router_link_losses: u64,
    pub iteration: u64,
    pub msd: Option<f64>,
    pub config_version: u64,
    pub seconds_since_last_iteration: Option<f64>,
}

async fn healthz(State((sources, id)): State<(Sources, usize)>) -> (StatusCode, Json<Health>) {
    let p = sources.progress.get();
    let age = p.at.map(|t| t.elapsed());
    let iterating = age.is_some_and(|a| a < STALE);
    let link = sources.link.get().map(|l| l.status());
    // before the session opened there is no link yet either
    let no_router = match &link {
        Some(l) => l.problem(),
        None if sources.client => {
            Some("no zenoh router link yet: opening the session (retrying)".to_string())
        }
        None => None,
    };
    let healthy = iterating && no_router.is_none();
    let (status, problem) = match (&no_router, iterating) {
        (Some(p), _) => ("no-router", Some(p.clone())),
        (None, false) => (
            "stale",
            Some(format!("no iteration for {} s or more", STALE.as_secs())),
        ),
        (None, true) => ("ok", None),
    };
    let body = Health {
        id,
        status,
        problem,
        router_link_losses: link.map_or(0, |l| l.losses),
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

/// Serves node `id`'s (1-based) health from `sources` on `listener` until `shutdown`.
pub async fn serve(
    sources: Sources,
    id: usize,
    listener: tokio::net::TcpListener,
    shutdown: CancellationToken,
) -> anyhow::Result<()> {
    let app = axum::Router::new()
        .route("/healthz", get(healthz))
        .with_state((sources, id));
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
