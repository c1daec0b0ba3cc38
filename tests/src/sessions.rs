//! The harness's zenoh sessions: loopback peers without gossip that open without waiting for
//! scouted peers (the harness waits for liveliness instead), on a fresh port or again on an old
//! one after a kill, and, secured, the clients of the routers ([`crate::routers`]) with their
//! certificates, exactly as the services configure them. Closing is bounded (it can block under loss).

use std::path::Path;
use std::time::Duration;

use diffusion_node::loopback;
use zenoh::Session;

use crate::{HarnessError, Identity};

/// How many times a restarted node tries its old endpoint (the old listener may linger).
const REOPEN_ATTEMPTS: usize = 20;

/// The harness's peers: the loopback peer without gossip, and `open` returns without waiting
/// for scouted peers (the harness waits for liveliness instead).
pub(crate) fn session_config(
    listen: &str,
    connect: &[String],
) -> Result<zenoh::Config, HarnessError> {
    let mut config = loopback::peer_config(&[listen.to_string()], connect)?;
    loopback::set(&mut config, "scouting/gossip/enabled", "false".into())?;
    loopback::set(
        &mut config,
        "open/return_conditions/connect_scouted",
        "false".into(),
    )?;
    Ok(config)
}

/// A session listening on a fresh loopback port: `(session, endpoint)`.
pub(crate) async fn open_fresh(connect: &[String]) -> Result<(Session, String), HarnessError> {
    loopback::open_on_free_port("tcp", |endpoint| session_config(endpoint, connect)).await
}

/// A client session of `who` to the secured harness's routers `connect` (the first it
/// reaches; with a router link, or an error), configured exactly as the services are.
pub async fn open_secured(
    dir: &Path,
    who: &Identity,
    deployment: diffusion_node::security::Deployment<'_>,
    connect: &[String],
) -> Result<Session, HarnessError> {
    let endpoint = connect.join(", ");
    let config = diffusion_node::security::secured_config(dir, who, deployment, &[], connect)
        .map_err(|e| HarnessError::Zenoh(e.to_string()))?;
    let session = zenoh::open(config).await.map_err(|e| HarnessError::Open {
        endpoint: endpoint.clone(),
        attempts: 1,
        reason: format!("as {who}: {e}"),
    })?;
    if let Some(problem) =
        diffusion_node::security::await_router(&session, Duration::from_secs(10)).await
    {
        return Err(HarnessError::Open {
            endpoint,
            attempts: 1,
            reason: format!("as {who}: {problem}"),
        });
    }
    Ok(session)
}

/// A session listening on `endpoint` again (after a kill).
pub(crate) async fn reopen(endpoint: &str, connect: &[String]) -> Result<Session, HarnessError> {
    let mut reason = String::new();
    for _ in 0..REOPEN_ATTEMPTS {
        match zenoh::open(session_config(endpoint, connect)?).await {
            Ok(session) => return Ok(session),
            Err(e) => reason = e.to_string(),
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    Err(HarnessError::Open {
        endpoint: endpoint.to_string(),
        attempts: REOPEN_ATTEMPTS,
        reason,
    })
}

/// Closes `session`, giving up after `timeout` (it can block under loss).
pub(crate) async fn close(session: Session, timeout: Duration) {
    if let Ok(Err(e)) = tokio::time::timeout(timeout, session.close()).await {
        tracing::debug!("closing a session: {e}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn session_configs_parse() {
        let config = session_config("tcp/127.0.0.1:7447", &["tcp/127.0.0.1:7448".into()]);
        assert!(config.is_ok(), "{:?}", config.err());
    }
}
