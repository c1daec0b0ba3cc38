//! The secured deployment's shape on loopback, to price TLS: one zenoh router and every node
//! its client, either plaintext TCP or what a secured deployment runs (TLS only, mutual TLS
//! with each node's own certificate, the router enforcing the network's ACL). Both transports
//! have the same hops (client → router → client), so their ratio is the cost of TLS and the
//! ACL alone, not of the router.

use std::path::Path;

use anyhow::{Result, anyhow};
use diffusion_node::security::{Deployment, await_router, secured_config};
use diffusion_security::Identity;
use std::time::Duration;
use zenoh::Session;

use crate::net;

/// A router and one client session per node.
pub struct Routed {
    pub router: Session,
    pub clients: Vec<Session>,
}

impl Routed {
    pub async fn close(self) {
        net::close_all(self.clients).await;
        net::close_all(vec![self.router]).await;
    }
}

/// A plaintext router or client: the loopback peer's configuration in another mode, gossip off.
fn plain_config(mode: &str, listen: &[String], connect: &[String]) -> Result<zenoh::Config> {
    let mut c = diffusion_node::loopback::peer_config(listen, connect)?;
    diffusion_node::loopback::set(&mut c, "mode", serde_json::to_string(mode)?)?;
    diffusion_node::loopback::set(&mut c, "scouting/gossip/enabled", "false".into())?;
    Ok(c)
}

/// Opens the router and `nodes` clients for `network`: plaintext, or with the certificates in
/// `certs` (then the router's ACL is the one of `network`).
pub async fn open(nodes: usize, network: &str, certs: Option<&Path>) -> Result<Routed> {
    let scheme = if certs.is_some() { "tls" } else { "tcp" };
    let deployment = Deployment {
        network,
        nodes,
        routers: &[],
    };
    let (router, endpoint) =
        diffusion_node::loopback::open_on_free_port::<anyhow::Error, _>(scheme, |endpoint| {
            let listen = &[endpoint.to_string()];
            Ok(match certs {
                Some(dir) => secured_config(dir, &Identity::ROUTER, deployment, listen, &[])?,
                None => plain_config("router", listen, &[])?,
            })
        })
        .await
        .map_err(|e| anyhow!("the {scheme} router did not open: {e}"))?;
    let connect = std::slice::from_ref(&endpoint);
    let mut clients = Vec::with_capacity(nodes);
    for k in 1..=nodes {
        let config = match certs {
            Some(dir) => secured_config(dir, &Identity::Node(k), deployment, &[], connect)
                .map_err(anyhow::Error::from),
            None => plain_config("client", &[], connect),
        };
        let session = match config {
            Ok(c) => zenoh::open(c).await.map_err(|e| anyhow!("client {k}: {e}")),
            Err(e) => Err(e),
        };
        let session = match session {
            Ok(s) => s,
            Err(e) => {
                Routed { router, clients }.close().await;
                return Err(e);
            }
        };
        if let Some(problem) = await_router(&session, Duration::from_secs(10)).await {
            clients.push(session);
            Routed { router, clients }.close().await;
            return Err(anyhow!("client {k} over {scheme}: {problem}"));
        }
        clients.push(session);
    }
    Ok(Routed { router, clients })
}
