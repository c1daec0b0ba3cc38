//! `diffusion dashboard`: the live rerun dashboard of a deployment. It reads the nodes'
//! network file (network name, scenario, zenoh settings), joins their zenoh network, and logs
//! every node's telemetry to rerun until Ctrl-C/SIGTERM: to a spawned `rerun` viewer when one
//! is on PATH, else to a web viewer served from this process (the URL is printed), or to an
//! `.rrd` file. Also the sink choice of `diffusion run`.

use std::net::IpAddr;
use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Result, anyhow};
use diffusion_dashboard::{Dashboard, DashboardReport, DashboardSpec, Sink};
use diffusion_estimator::Scenario;
use diffusion_node::NetworkFile;
use tokio_util::sync::CancellationToken;

use crate::UsageError;

/// Where the recording goes: shared by `diffusion dashboard` and `diffusion run`.
#[derive(Debug, Clone, clap::Args)]
pub struct SinkArgs {
    /// Save the recording to this `.rrd` file instead of showing it live.
    #[arg(long, value_name = "FILE")]
    pub rrd: Option<PathBuf>,
    /// Serve the web viewer from this process even when a `rerun` viewer is on PATH.
    #[arg(long, conflicts_with = "rrd")]
    pub serve: bool,
    /// Port of the served web viewer (0: a free one).
    #[arg(long, default_value_t = 0, value_name = "PORT")]
    pub web_port: u16,
    /// Port of the served gRPC data stream the web viewer connects to (0: a free one).
    #[arg(long, default_value_t = 0, value_name = "PORT")]
    pub grpc_port: u16,
    /// Address the web viewer and gRPC server bind (0.0.0.0 to reach them from the LAN).
    #[arg(long, default_value = "127.0.0.1", value_name = "IP")]
    pub viewer_bind: IpAddr,
    /// Send a live viewer every point of every node, however large the network (from 17
    /// nodes on, each node's own series are otherwise thinned to one point every N/50 s so
    /// that a viewer drawing a few frames per second keeps up; an `--rrd` file always has
    /// every point).
    #[arg(long)]
    pub every_point: bool,
}

impl SinkArgs {
    /// Refuses an `--rrd` file in a directory that does not exist (before anything starts).
    pub fn check(&self) -> Result<(), UsageError> {
        if let Some(parent) = self.rrd.as_ref().and_then(|p| p.parent())
            && !parent.as_os_str().is_empty()
            && !parent.is_dir()
        {
            return Err(UsageError(format!(
                "--rrd: directory {} does not exist",
                parent.display()
            )));
        }
        Ok(())
    }

    /// The sink: `--rrd`, `--serve` (or ports given), else spawn a viewer if on PATH, else serve.
    pub fn sink(&self) -> Sink {
        if let Some(path) = &self.rrd {
            return Sink::Rrd(path.clone());
        }
        if self.serve || self.web_port != 0 || self.grpc_port != 0 {
            return Sink::Serve {
                web_port: self.web_port,
                grpc_port: self.grpc_port,
            };
        }
        Sink::Auto
    }
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The network file (TOML; commented example: config/network.toml).
    #[arg(long)]
    config: PathBuf,
    #[command(flatten)]
    sink: SinkArgs,
    /// Zenoh endpoint to listen on (repeatable; overrides the file's `[zenoh] listen`).
    #[arg(long = "listen", value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Zenoh endpoint to connect to (repeatable; overrides the file's `[zenoh] connect`).
    #[arg(long = "connect", value_name = "ENDPOINT")]
    connect: Vec<String>,
}

/// Starts the dashboard of `network` on `session` and says where to look.
pub async fn start(
    session: &zenoh::Session,
    network: &str,
    scenario: Arc<Scenario>,
    sink: &SinkArgs,
    shutdown: CancellationToken,
) -> Result<Dashboard> {
    let mut spec = DashboardSpec::new(network, scenario, sink.sink());
    spec.bind_ip = sink.viewer_bind;
    if sink.every_point {
        spec.policy = diffusion_dashboard::Policy::default();
    }
    let dashboard = Dashboard::start(session, spec, shutdown)
        .await
        .map_err(|e| anyhow!("dashboard: {e}"))?;
    match (dashboard.sink(), dashboard.url()) {
        (_, Some(url)) => eprintln!("dashboard: open {url}"),
        (Sink::Rrd(path), _) => eprintln!("dashboard: recording to {}", path.display()),
        (Sink::Spawn, _) => eprintln!("dashboard: streaming to the rerun viewer"),
        (other, None) => eprintln!("dashboard: {other:?}"),
    }
    Ok(dashboard)
}

/// One line on what the dashboard logged.
pub fn summary(report: &DashboardReport) -> String {
    let s = &report.stats;
    let mut line = format!(
        "dashboard: {} telemetry reports received, {} logged, {} decimated, {} malformed; network/msd_db: {} values{}",
        s.received,
        s.logged,
        s.decimated,
        s.malformed,
        s.network_points,
        s.last_iteration
            .map(|t| format!(" up to iteration {t}"))
            .unwrap_or_default()
    );
    if let Sink::Rrd(path) = &report.sink {
        line.push_str(&format!("; saved to {}", path.display()));
    }
    line
}

pub fn run(args: Args) -> Result<()> {
    let mut file = NetworkFile::load(&args.config)?;
    file.zenoh.override_endpoints(&args.listen, &args.connect);
    args.sink.check()?;
    let scenario = Arc::new(file.scenario()?);
    let who = diffusion_security::Identity::Dashboard;
    let zenoh_config = file.zenoh_config_as(&who)?;
    let expires = file.certificate_expiry(&who);
    crate::shutdown::init_logging();
    let rt = crate::shutdown::runtime()?;
    rt.block_on(async move {
        let shutdown = crate::shutdown::on_signal();
        crate::shutdown::watch_expiry(who, expires, &shutdown);
        let Some(opened) = crate::session::open(&file, &who, zenoh_config, &shutdown).await? else {
            return Ok(());
        };
        let session = opened.session;
        eprintln!(
            "diffusion dashboard: network `{}` ({} nodes); Ctrl-C stops",
            file.network,
            scenario.nodes()
        );
        let dashboard = start(
            &session,
            &file.network,
            scenario,
            &args.sink,
            shutdown.child_token(),
        )
        .await?;
        shutdown.cancelled().await;
        let report = dashboard.finish().await;
        crate::shutdown::close(session).await;
        let report = report.map_err(|e| anyhow!("dashboard: {e}"))?;
        println!("{}", summary(&report));
        Ok(())
    })
}
