//! `diffusion router`: a zenoh router for a deployment. Since zenoh 1.9 peers do not relay for
//! each other, so a deployment either links every pair of nodes (a clique of explicit
//! endpoints) or makes the nodes clients of a router they all reach: this one, so that an
//! image holding the `diffusion` binary is all a deployment needs (no separate `zenohd`).

use anyhow::{Result, anyhow};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Zenoh endpoint to listen on (repeatable).
    #[arg(
        long = "listen",
        value_name = "ENDPOINT",
        default_value = "tcp/0.0.0.0:7447"
    )]
    listen: Vec<String>,
    /// Other routers to connect to (repeatable), e.g. one per host of a LAN.
    #[arg(long = "connect", value_name = "ENDPOINT")]
    connect: Vec<String>,
}

pub fn run(args: Args) -> Result<()> {
    let mut config = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: String| {
        c.insert_json5(k, &v)
            .map_err(|e| anyhow!("zenoh config {k}: {e}"))
    };
    set(&mut config, "mode", "\"router\"".into())?;
    set(&mut config, "scouting/multicast/enabled", "false".into())?;
    set(
        &mut config,
        "listen/endpoints",
        serde_json::to_string(&args.listen)?,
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
            .map_err(|e| anyhow!("cannot start the zenoh router on {:?}: {e}", args.listen))?;
        eprintln!(
            "diffusion router: zenoh router on {} (zid {}); Ctrl-C stops",
            args.listen.join(", "),
            session.zid()
        );
        shutdown.cancelled().await;
        crate::shutdown::close(session).await;
        Ok(())
    })
}
