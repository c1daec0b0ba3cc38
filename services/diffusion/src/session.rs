//! Opening a service's zenoh session as its identity. A client of the routers (every service
//! of a secured deployment but the routers) never gives up on the network: it retries until a
//! router answers and is watched afterwards ([`diffusion_node::router_link`]), so a flood, a
//! router restart or a network that is not there yet costs a wait, never an exit. A peer or a
//! router opens once, and an error is the service's error.

use std::sync::Arc;

use anyhow::{Result, anyhow};
use diffusion_node::NetworkFile;
use diffusion_node::router_link::{self, RouterLink};
use diffusion_security::Identity;
use tokio_util::sync::CancellationToken;

/// An open session, and the router link of a client (`None` for a peer or a router).
pub struct Opened {
    pub session: zenoh::Session,
    pub link: Option<Arc<RouterLink>>,
}

/// Whether `who` is a client of the routers under `file`.
pub(crate) fn is_client(file: &NetworkFile, who: &Identity) -> bool {
    !who.is_router() && (file.secured() || file.zenoh.mode.as_deref() == Some("client"))
}

/// Opens `config` (from [`NetworkFile::zenoh_config_as`]) for `who` (module docs); `None`
/// when `shutdown` fired before a client reached a router.
pub async fn open(
    file: &NetworkFile,
    who: &Identity,
    config: zenoh::Config,
    shutdown: &CancellationToken,
) -> Result<Option<Opened>> {
    if !is_client(file, who) {
        let session = zenoh::open(config)
            .await
            .map_err(|e| anyhow!("zenoh: {e}"))?;
        return Ok(Some(Opened {
            session,
            link: None,
        }));
    }
    let endpoints = file.connect_for(who).join(", ");
    let link = Arc::new(RouterLink::default());
    let name = who.to_string();
    let Some(session) = router_link::open_client(config, &name, &endpoints, &link, shutdown).await
    else {
        return Ok(None);
    };
    tokio::spawn(router_link::watch(
        session.clone(),
        name,
        link.clone(),
        shutdown.child_token(),
    ));
    Ok(Some(Opened {
        session,
        link: Some(link),
    }))
}
