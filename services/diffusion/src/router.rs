//! `diffusion router`: a zenoh router for a deployment. Since zenoh 1.9 peers do not relay for
//! each other, so a deployment either links every pair of nodes (a clique of explicit
//! endpoints) or makes the nodes clients of a router they all reach: this one, so that an
//! image holding the `diffusion` binary is all a deployment needs (no separate `zenohd`).
//!
//! With `--config FILE` whose `[security]` names the certificates, it is the deployment's
//! enforcer: it listens on TLS only, requires every client's certificate (mutual TLS), and
//! applies the access-control list generated from the network file (who may put or serve
//! what, by the certificates' common names; default deny).

use std::path::PathBuf;

use anyhow::{Result, anyhow};
use diffusion_node::NetworkFile;
use diffusion_security::Identity;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Zenoh endpoint to listen on (repeatable; default tcp/0.0.0.0:7447, or tls/0.0.0.0:7447
    /// when the network file is secured).
    #[arg(long = "listen", value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Other routers to connect to (repeatable), e.g. one per host of a LAN.
    #[arg(long = "connect", value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// The deployment's network file: with `[security]`, TLS only, mutual TLS and the ACL.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<()> {
    let file = args.config.as_deref().map(NetworkFile::load).transpose()?;
    let secured = file.as_ref().is_some_and(NetworkFile::secured);
    let listen = if args.listen.is_empty() {
        vec![
            if secured {
                "tls/0.0.0.0:7447"
            } else {
                "tcp/0.0.0.0:7447"
            }
            .to_string(),
        ]
    } else {
        args.listen.clone()
    };
    let mut config = match &file {
        Some(file) => {
            let mut file = file.clone();
            file.zenoh.mode = Some("router".into());
            // the file's `connect` names this router for its clients; the router itself
            // connects only where --connect says (other routers)
            file.zenoh.listen = listen.clone();
            file.zenoh.connect = args.connect.clone();
            file.zenoh_config_as(&Identity::Router)?
        }
        None => zenoh::Config::default(),
    };
    let set = |c: &mut zenoh::Config, k: &str, v: String| {
        c.insert_json5(k, &v)
            .map_err(|e| anyhow!("zenoh config {k}: {e}"))
    };
    set(&mut config, "mode", "\"router\"".into())?;
    set(&mut config, "scouting/multicast/enabled", "false".into())?;
    set(
        &mut config,
        "listen/endpoints",
        serde_json::to_string(&listen)?,
    )?;
    if !args.connect.is_empty() {
        set(
            &mut config,
            "connect/endpoints",
            serde_json::to_string(&args.connect)?,
        )?;
    }
    crate::shutdown::init_logging();
    let rt = crate::shutdown::runtime()?;
    rt.block_on(async move {
        let shutdown = crate::shutdown::on_signal();
        let session = zenoh::open(config)
            .await
            .map_err(|e| anyhow!("cannot start the zenoh router on {listen:?}: {e}"))?;
        let mode = if secured {
            "mutual TLS only, ACL enforced by certificate common name"
        } else {
            "PLAINTEXT, no access control: anyone who reaches it can publish as any node (add [security] to the network file)"
        };
        eprintln!(
            "diffusion router: zenoh router on {} (zid {}; {mode}); Ctrl-C stops",
            listen.join(", "),
            session.zid()
        );
        shutdown.cancelled().await;
        crate::shutdown::close(session).await;
        Ok(())
    })
}
