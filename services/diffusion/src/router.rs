//! `diffusion router`: a zenoh router for a deployment. Since zenoh 1.9 peers do not relay for
//! each other, so a deployment either links every pair of nodes (a clique of explicit
//! endpoints) or makes the nodes clients of a router they all reach: this one, so that an
//! image holding the `diffusion` binary is all a deployment needs (no separate `zenohd`).
//!
//! With `--config FILE` whose `[security]` names the certificates, it is the deployment's
//! enforcer: it listens on TLS only, requires every client's certificate (mutual TLS), and
//! applies the access-control list generated from the network file (who may put or serve
//! what, by the certificates' common names; default deny).
//!
//! Several routers: the network file's `[routers]` names them (`a = "tls/router-a:7447"`), and
//! `--name a` runs that one as `router-a`: it listens on its endpoint's port, links to every
//! other router of the file over mutual TLS (retrying for as long as one is away), and
//! enforces the per-node rules on the links of its own clients. No router is a single point
//! of failure: a client that loses its router links to another.
//!
//! A secured router enforces revocation: it follows the network's configuration versions and
//! refuses the revoked identities' certificates, on new links and on those they hold
//! ([`diffusion_node::revocation`]).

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
    /// Other routers to connect to (repeatable), beside the other routers of the network
    /// file's `[routers]`.
    #[arg(long = "connect", value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// Which router of the network file's `[routers]` this is (its identity is
    /// `router-<NAME>`; default: the one unnamed `router`).
    #[arg(long, value_name = "NAME")]
    name: Option<String>,
    /// The deployment's network file: with `[security]`, TLS only, mutual TLS and the ACL.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
}

/// The port of an endpoint `proto/host:port`, when it has one.
pub(crate) fn port_of(endpoint: &str) -> Option<u16> {
    let address = endpoint.split(['#', '?']).next()?;
    address.rsplit(':').next()?.parse().ok()
}

pub fn run(args: Args) -> Result<()> {
    let file = args.config.as_deref().map(NetworkFile::load).transpose()?;
    let secured = file.as_ref().is_some_and(NetworkFile::secured);
    let who = match &args.name {
        None => Identity::ROUTER,
        Some(name) => {
            let known = file.as_ref().is_some_and(|f| f.routers.contains_key(name));
            if !known {
                return Err(crate::UsageError(format!(
                    "--name {name}: the network file's [routers] has no router `{name}`"
                ))
                .into());
            }
            Identity::Router(
                diffusion_security::RouterName::new(name)
                    .map_err(|e| crate::UsageError(e.to_string()))?,
            )
        }
    };
    // its own endpoint's port, on every interface
    let own_port = match (&args.name, &file) {
        (Some(name), Some(file)) => file.routers.get(name).and_then(|e| port_of(e)),
        _ => None,
    }
    .unwrap_or(7447);
    let listen = if args.listen.is_empty() {
        let proto = if secured { "tls" } else { "tcp" };
        vec![format!("{proto}/0.0.0.0:{own_port}")]
    } else {
        args.listen.clone()
    };
    let listen: Vec<String> = listen
        .iter()
        .map(|e| diffusion_node::security::bounded_listen_endpoint(e))
        .collect();
    // the other routers of the file, and --connect
    let connect: Vec<String> = file
        .as_ref()
        .map(|f| f.connect_for(&who))
        .unwrap_or_default()
        .into_iter()
        .chain(args.connect.iter().cloned())
        .collect();
    let mut config = match &file {
        Some(file) => {
            let mut file = file.clone();
            file.zenoh.mode = Some("router".into());
            // the file's `connect` names the routers for their clients; a router connects to
            // the other routers (and where --connect says)
            file.zenoh.listen = listen.clone();
            file.zenoh.connect = connect.clone();
            file.zenoh_config_as(&who)?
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
    if !connect.is_empty() {
        set(
            &mut config,
            "connect/endpoints",
            serde_json::to_string(&connect)?,
        )?;
    }
    let expires = file.as_ref().and_then(|f| f.certificate_expiry(&who));
    crate::shutdown::init_logging();
    let rt = crate::shutdown::runtime()?;
    rt.block_on(async move {
        let shutdown = crate::shutdown::on_signal();
        crate::shutdown::watch_expiry(who, expires, &shutdown);
        let session = zenoh::open(config)
            .await
            .map_err(|e| anyhow!("cannot start the zenoh router on {listen:?}: {e}"))?;
        let mode = if secured {
            "mutual TLS only, ACL enforced by certificate common name"
        } else {
            "PLAINTEXT, no access control: anyone who reaches it can publish as any node (add [security] to the network file)"
        };
        let mesh = if connect.is_empty() {
            String::new()
        } else {
            format!("; linking to {}", connect.join(", "))
        };
        eprintln!(
            "diffusion router: {who}, zenoh router on {} (zid {}; {mode}{mesh}); Ctrl-C stops",
            listen.join(", "),
            session.zid()
        );
        // a secured router enforces the revoked set of the network's configuration, live
        let enforcing = match &file {
            Some(f) if secured => {
                let topology = f.scenario().ok().map(|s| s.topology);
                Some(tokio::spawn(diffusion_node::revocation::enforce(
                    session.clone(),
                    diffusion_node::Keys::new(&f.network),
                    topology,
                    who.to_string(),
                    shutdown.clone(),
                )))
            }
            _ => None,
        };
        shutdown.cancelled().await;
        if let Some(task) = enforcing {
            let _ = task.await;
        }
        crate::shutdown::close(session).await;
        Ok(())
    })
}
