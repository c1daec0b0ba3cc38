//! `diffusion node --health ADDR`: a node's health endpoint, for container health checks and
//! load balancers. It follows the node's own telemetry on its zenoh session (a local
//! subscription: the node service itself is unchanged) and serves `GET /healthz`:
//! 200 with the latest iteration, MSD and configuration version while the node iterates, 503
//! when it has not iterated for `STALE` (stuck, or waiting for its neighbours).

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use axum::routing::get;
use diffusion_node::Keys;
use diffusion_proto::pb;
use prost::Message;
use serde_json::{Value, json};
use tokio_util::sync::CancellationToken;

/// A node that has not iterated for this long is unhealthy.
pub const STALE: Duration = Duration::from_secs(5);

#[derive(Debug, Default)]
struct Seen {
    latest: Option<pb::Telemetry>,
    at: Option<Instant>,
}

type Shared = Arc<Mutex<Seen>>;

async fn healthz(State(seen): State<(Shared, usize)>) -> (StatusCode, Json<Value>) {
    let (seen, id) = seen;
    let s = seen.lock().unwrap_or_else(|e| e.into_inner());
    let age = s.at.map(|t| t.elapsed());
    let healthy = age.is_some_and(|a| a < STALE);
    let t = s.latest.as_ref();
    let body = json!({
        "id": id,
        "status": if healthy { "ok" } else { "stale" },
        "iteration": t.map_or(0, |t| t.seq),
        "msd": t.and_then(|t| t.msd),
        "config_version": t.map_or(0, |t| t.config_version),
        "seconds_since_last_iteration": age.map(|a| a.as_secs_f64()),
    });
    let status = if healthy {
        StatusCode::OK
    } else {
        StatusCode::SERVICE_UNAVAILABLE
    };
    (status, Json(body))
}

/// Serves node `id`'s (1-based) health on `listener` until `shutdown`.
pub async fn serve(
    session: zenoh::Session,
    keys: Keys,
    id: usize,
    listener: tokio::net::TcpListener,
    shutdown: CancellationToken,
) -> anyhow::Result<()> {
    let seen: Shared = Arc::default();
    let subscriber = {
        let seen = seen.clone();
        session
            .declare_subscriber(keys.telemetry(id))
            .callback(move |sample| {
                if let Ok(t) = pb::Telemetry::decode(&*sample.payload().to_bytes()) {
                    let mut s = seen.lock().unwrap_or_else(|e| e.into_inner());
                    s.latest = Some(t);
                    s.at = Some(Instant::now());
                }
            })
            .await
            .map_err(|e| anyhow::anyhow!("zenoh: {e}"))?
    };
    let app = axum::Router::new()
        .route("/healthz", get(healthz))
        .with_state((seen, id));
    axum::serve(listener, app)
        .with_graceful_shutdown(shutdown.cancelled_owned())
        .await?;
    drop(subscriber);
    Ok(())
}
