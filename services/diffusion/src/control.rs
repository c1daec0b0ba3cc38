//! `diffusion control --config FILE`: the control API of a deployment. It reads the same
//! network file as the nodes (their scenario, scheme and zenoh settings, so its version 0 is
//! what they start with) plus its `[control]` table, joins the nodes' zenoh network, and
//! serves the REST API until Ctrl-C/SIGTERM. Without `token`/`token_env` in the file, a
//! non-empty `DIFFUSION_API_TOKEN` in the environment is the bearer token.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Result, anyhow};
use diffusion_control::{ControlSection, ServeError, serve_with, zenoh_state};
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
    /// Serve mutations without a bearer token on an address other than loopback (refused
    /// otherwise: anyone on the LAN could reconfigure the network).
    #[arg(long)]
    insecure: bool,
    /// Where to keep the version the network runs, loaded at start so that a restart comes
    /// back to it (overrides the file's `[control] state_file`).
    #[arg(long, value_name = "FILE")]
    state: Option<PathBuf>,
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
    let mut section: ControlSection = file.control_section()?;
    section.token_file = section.token_file.map(|p| file.resolve_path(&p));
    let mut options = section
        .options()
        .map_err(|e| UsageError(format!("[control]: {e}")))?;
    // like `diffusion run`: the environment's token when the file names none
    if section.token.is_none() && section.token_env.is_none() && section.token_file.is_none() {
        options.token = diffusion_control::token_from_env();
    }
    if options.token.is_some() {
        eprintln!("diffusion control: mutations need `Authorization: Bearer <token>`");
    }
    // the flag is relative to the working directory, the file's key to the network file
    let state_path = args
        .state
        .clone()
        .or_else(|| section.state_file.as_ref().map(|p| file.resolve_path(p)));
    options.state_file = state_path
        .as_ref()
        .map(|p| diffusion_control::StateFile::new(p, file.network.clone()));
    // version 0 is what the nodes of this file run before any change
    options.telemetry_hz = file.node.telemetry_hz;
    let addr = args.api.clone().unwrap_or_else(|| section.listen.clone());
    let (scenario, notice) = file.deployment_scenario()?;
    if let Some(notice) = notice {
        eprintln!("diffusion control: {notice}");
    }
    let scenario = Arc::new(scenario);
    let scheme = file.scheme_index(&scenario)?;
    // a state file that cannot be used is one line before anything starts (the service
    // loads it again once its zenoh session is open)
    if let Some(state) = &options.state_file {
        state
            .load(&scenario, options.telemetry_hz)
            .map_err(|e| UsageError(e.to_string()))?;
    }
    let who = diffusion_security::Identity::Control;
    let zenoh_config = file.zenoh_config_as(&who)?;
    let expires = file.certificate_expiry(&who);
    options.own_certificate = expires.map(|not_after| diffusion_control::CertificateExpiry {
        identity: who.to_string(),
        not_after,
    });
    crate::shutdown::init_logging();
    let rt = crate::shutdown::runtime()?;
    rt.block_on(async move {
        let shutdown = crate::shutdown::on_signal();
        crate::shutdown::watch_expiry(who, expires, &shutdown);
        let listener = tokio::net::TcpListener::bind(&addr)
            .await
            .map_err(|e| anyhow!("cannot listen on {addr}: {e} (pass --api ADDR)"))?;
        let local = listener.local_addr()?;
        if !local.ip().is_loopback() && options.token.is_none() && !args.insecure {
            return Err(UsageError(format!(
                "refusing to serve the control API on {local} without a token: anyone who reaches it could reconfigure the network; set DIFFUSION_API_TOKEN (or [control] token/token_env), listen on 127.0.0.1, or pass --insecure"
            ))
            .into());
        }
        if options.token.is_none() {
            eprintln!(
                "diffusion control: no API token: mutations are open to whoever reaches {local}"
            );
        }
        // secured: the API speaks HTTPS with the control identity's certificate
        let serve_options = match file.certs_dir() {
            Some(dir) => {
                let files = diffusion_security::tls_files(&dir, &who);
                let tls = diffusion_control::http::server_tls(&files.cert, &files.key)
                    .map_err(|e| UsageError(format!("the API's TLS certificate: {e}")))?;
                diffusion_control::ServeOptions {
                    tls: Some(tls),
                    ..diffusion_control::ServeOptions::default()
                }
            }
            None => diffusion_control::ServeOptions::default(),
        };
        let url_scheme = if serve_options.tls.is_some() { "https" } else { "http" };
        let Some(opened) = crate::session::open(&file, &who, zenoh_config, &shutdown).await?
        else {
            return Ok(());
        };
        let session = opened.session;
        let mut options = options;
        options.router_link = opened.link.map(|link| {
            diffusion_control::RouterLinkProbe(Arc::new(move || {
                let s = link.status();
                diffusion_control::RouterLinkHealth {
                    linked: s.linked,
                    losses: s.losses,
                    problem: s.problem(),
                }
            }))
        });
        let served = async {
            let (state, _nodes) =
                zenoh_state(&session, &file.network, scenario.clone(), scheme, options).await?;
            let current = state.current();
            let kept = match &state_path {
                Some(p) => format!("kept in {}", p.display()),
                None => "not kept: a restart starts again at version 0 (--state FILE)".into(),
            };
            eprintln!(
                "diffusion control: network `{}` ({} nodes, version {}: {}; {kept}), API on {url_scheme}://{local} (GET /v1/network, /openapi.json); Ctrl-C stops",
                file.network,
                scenario.nodes(),
                current.version,
                current.config.scheme(),
            );
            serve_with(listener, state, serve_options, shutdown).await?;
            Ok::<(), ServeError>(())
        }
        .await;
        crate::shutdown::close(session).await;
        served.map_err(serve_error)
    })
}
