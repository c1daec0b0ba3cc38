//! `diffusion control --config FILE`: the control API of a deployment. It reads the same
//! network file as the nodes (their scenario, scheme and zenoh settings, so its version 0 is
//! what they start with) plus its `[control]` table, joins the nodes' zenoh network, and
//! serves the REST API until Ctrl-C/SIGTERM. Without `token`/`token_env` in the file, a
//! non-empty `DIFFUSION_API_TOKEN` in the environment is the bearer token.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Result, anyhow};
use diffusion_control::{ControlSection, ServeError, serve_zenoh};
use diffusion_node::NetworkFile;

use crate::UsageError;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The network file (TOML; commented example: config/network.toml); its `[control]`
    /// table configures the API.
    #[arg(long)]
    config: PathBuf,
    /// Address of the REST API (overrides the file's `[control] listen`; default
    /// 127.0.0.1:8080).
    #[arg(long, value_name = "ADDR")]
    api: Option<String>,
    /// Zenoh endpoint to listen on (repeatable; overrides the file's `[zenoh] listen`).
    #[arg(long = "listen", value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Zenoh endpoint to connect to (repeatable; overrides the file's `[zenoh] connect`).
    #[arg(long = "connect", value_name = "ENDPOINT")]
    connect: Vec<String>,
}

/// A configuration refused at start (bad token settings, a scheme the validation refuses)
/// is a usage error (exit 2); anything else is a failure.
pub fn serve_error(e: ServeError) -> anyhow::Error {
    match e {
        ServeError::Start(s) => UsageError(s.to_string()).into(),
        ServeError::Nodes(n) => UsageError(n.to_string()).into(),
        other => anyhow!(other),
    }
}

pub fn run(args: Args) -> Result<()> {
    let mut file = NetworkFile::load(&args.config)?;
    file.zenoh.override_endpoints(&args.listen, &args.connect);
    let section: ControlSection = file.control_section()?;
    let mut options = section
        .options()
        .map_err(|e| UsageError(format!("[control]: {e}")))?;
    // like `diffusion run`: the environment's token when the file names none
    if section.token.is_none() && section.token_env.is_none() {
        options.token = std::env::var("DIFFUSION_API_TOKEN")
            .ok()
            .filter(|t| !t.is_empty());
    }
    if options.token.is_some() {
        eprintln!("diffusion control: mutations need `Authorization: Bearer <token>`");
    }
    let addr = args.api.clone().unwrap_or_else(|| section.listen.clone());
    let scenario = Arc::new(file.scenario()?);
    let scheme = file.scheme_index(&scenario)?;
    let zenoh_config = file.zenoh_config()?;
    crate::shutdown::init_logging();
    let rt = crate::shutdown::runtime()?;
    rt.block_on(async move {
        let shutdown = crate::shutdown::on_signal();
        let listener = tokio::net::TcpListener::bind(&addr)
            .await
            .map_err(|e| anyhow!("cannot listen on {addr}: {e} (pass --api ADDR)"))?;
        let local = listener.local_addr()?;
        let session = zenoh::open(zenoh_config)
            .await
            .map_err(|e| anyhow!("zenoh: {e}"))?;
        eprintln!(
            "diffusion control: network `{}` ({} nodes, version 0: {}), API on http://{local} (GET /v1/network, /openapi.json); Ctrl-C stops",
            file.network,
            scenario.nodes(),
            scenario.schemes[scheme].label,
        );
        let served = serve_zenoh(
            &session,
            &file.network,
            scenario,
            scheme,
            options,
            listener,
            shutdown,
        )
        .await;
        crate::shutdown::close(session).await;
        served.map_err(serve_error)
    })
}
