//! Opening a service's zenoh session: as its identity, and with a clear error when it cannot
//! reach the network (zenoh's own error names no reason: a refused certificate is only a TLS
//! warning in the router's log).

use std::time::Duration;

use anyhow::{Result, anyhow};
use diffusion_node::NetworkFile;
use diffusion_security::Identity;

/// How long a secured client waits for its link to the router.
pub const ROUTER_WAIT: Duration = Duration::from_secs(10);

/// Opens `config` (from [`NetworkFile::zenoh_config_as`]) for `who`; with `[security]`, a
/// client must have a router within [`ROUTER_WAIT`].
pub async fn open(
    file: &NetworkFile,
    who: &Identity,
    config: zenoh::Config,
) -> Result<zenoh::Session> {
    let endpoints = file.zenoh.connect.join(", ");
    let session = zenoh::open(config).await.map_err(|e| {
        if file.secured() {
            anyhow!(
                "zenoh: {who} could not connect to {endpoints} over TLS ({e}); its certificate is valid, so check that the router runs, is reachable, and trusts this CA"
            )
        } else {
            anyhow!("zenoh: {e}")
        }
    })?;
    if file.secured()
        && !matches!(who, Identity::Router)
        && let Some(problem) = diffusion_node::security::await_router(&session, ROUTER_WAIT).await
    {
        crate::shutdown::close(session).await;
        return Err(anyhow!("zenoh: {who}: {problem} ({endpoints})"));
    }
    Ok(session)
}
