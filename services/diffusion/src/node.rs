//! `diffusion node --config FILE --id K`: one node of a deployment, with its own zenoh
//! session, until its iterations are done or Ctrl-C/SIGTERM. Prints its final report as one
//! JSON line on stdout.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context, Result};
use diffusion_node::{NetworkFile, NodeReport, run_node};
use serde::Serialize;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The network file (TOML; commented example: config/network.toml).
    #[arg(long)]
    config: PathBuf,
    /// This node's id, 1..=N.
    #[arg(long)]
    id: usize,
    /// Zenoh endpoint to listen on (repeatable; overrides the file's `[zenoh] listen`).
    #[arg(long = "listen", value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Zenoh endpoint to connect to (repeatable; overrides the file's `[zenoh] connect`).
    #[arg(long = "connect", value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// Stop after this many iterations (overrides the file's `iterations`).
    #[arg(long)]
    iterations: Option<u64>,
    /// Serve `GET /healthz` on this address (200 while the node iterates, 503 when it has
    /// not for 5 s), for container health checks.
    #[arg(long, value_name = "ADDR")]
    health: Option<String>,
    /// Red-team testing only: if the scenario's `[attack]` names this node, run the attack
    /// (broadcast lies through the scheme's encoder, or corrupt the sensor). Off unless given:
    /// without it every node is honest whatever the scenario says.
    #[arg(long)]
    red_team_attack: bool,
}

pub fn run(args: Args) -> Result<()> {
    let mut file = NetworkFile::load(&args.config)?;
    file.zenoh.override_endpoints(&args.listen, &args.connect);
    if args.iterations.is_some() {
        file.iterations = args.iterations;
    }
    let (scenario, notice) = file.deployment_scenario()?;
    if let Some(notice) = notice {
        eprintln!("diffusion node {}: {notice}", args.id);
    }
    let scenario = Arc::new(scenario);
    let mut spec = file.node_spec(scenario, args.id)?;
    spec.red_team = args.red_team_attack;
    let who = diffusion_security::Identity::Node(args.id);
    let config = file.zenoh_config_as(&who)?;
    spec.certificate_expires = file.certificate_expiry(&who);
    crate::shutdown::init_logging();
    let rt = crate::shutdown::runtime()?;
    let report = rt.block_on(async move {
        let shutdown = crate::shutdown::on_signal();
        crate::shutdown::watch_expiry(who, spec.certificate_expires, &shutdown);
        let health_listener = match &args.health {
            Some(addr) => Some(
                tokio::net::TcpListener::bind(addr)
                    .await
                    .map_err(|e| anyhow::anyhow!("--health: cannot listen on {addr}: {e}"))?,
            ),
            None => None,
        };
        if let Some(attack) = &spec.scenario.attack
            && !spec.red_team
            && attack.attacks(spec.index)
        {
            tracing::warn!(
                "the scenario's [attack] names node {}: ignored (honest) without --red-team-attack",
                args.id
            );
        }
        // the health endpoint answers from the start: 503 with the reason while there is no
        // router yet (a client never gives up on the network, crate::session)
        let health_stop = shutdown.child_token();
        let mut spec = spec;
        let progress = Arc::new(diffusion_node::Progress::default());
        let link = Arc::new(std::sync::OnceLock::new());
        let health = health_listener.map(|listener| {
            spec.progress = Some(progress.clone());
            tokio::spawn(crate::health::serve(
                crate::health::Sources {
                    progress: progress.clone(),
                    link: link.clone(),
                    client: crate::session::is_client(&file, &who),
                },
                args.id,
                listener,
                health_stop.clone(),
            ))
        });
        let Some(opened) = crate::session::open(&file, &who, config, &shutdown).await? else {
            // stopped before any router answered: nothing ran, nothing to report
            health_stop.cancel();
            return Ok(None);
        };
        let session = opened.session;
        if let Some(l) = opened.link {
            let _ = link.set(l);
        }
        tracing::info!(
            "node {} of network `{}` running ({:?})",
            args.id,
            spec.network,
            spec.mode
        );
        let report = run_node(&session, spec, shutdown).await;
        health_stop.cancel();
        if let Some(task) = health {
            match task.await {
                Ok(Err(e)) => tracing::warn!("health endpoint: {e}"),
                Err(e) => tracing::warn!("health endpoint task: {e}"),
                Ok(Ok(())) => {}
            }
        }
        crate::shutdown::close(session).await;
        report
            .with_context(|| format!("node {}", args.id))
            .map(Some)
    })?;
    if let Some(report) = report {
        println!("{}", serde_json::to_string(&ReportLine::new(&report))?);
    }
    Ok(())
}

/// A node's final report, the JSON line `diffusion node` prints (ids 1-based), with the CPU
/// time this process used so far.
#[derive(Debug, Serialize)]
pub struct ReportLine<'a> {
    pub id: usize,
    pub iterations: u64,
    pub estimate: &'a [f64],
    pub msd: Option<f64>,
    pub payload_bits_sent: u64,
    pub encoded_bytes_sent: u64,
    pub telemetry_bytes_sent: u64,
    pub ack_bytes_sent: u64,
    pub reply_bytes_sent: u64,
    pub published_bytes: u64,
    pub published_bytes_per_iteration: Option<f64>,
    pub joined_at: u64,
    pub rounds_timed_out: u64,
    pub updates_sent: u64,
    pub updates_received: u64,
    pub updates_dropped: u64,
    /// Malformed, forged and refused by the scheme's checks.
    pub updates_rejected: u64,
    pub updates_forged: u64,
    pub updates_implausible: u64,
    pub replica_recoveries: u64,
    pub resyncs: u64,
    pub bad_samples: u64,
    pub bad_configs: u64,
    pub config_version: u64,
    pub excluded: Vec<usize>,
    pub exclusions: u64,
    pub compromised: bool,
    /// The whole process since it started (its session, the node, the health endpoint).
    pub cpu_seconds: Option<f64>,
    pub cpu_us_per_iteration: Option<f64>,
}

impl<'a> ReportLine<'a> {
    pub fn new(r: &'a NodeReport) -> Self {
        let cpu = diffusion_node::process_cpu_time();
        let run = r.iterations_run();
        Self {
            id: r.index + 1,
            iterations: r.iterations,
            estimate: &r.estimate,
            msd: r.msd,
            payload_bits_sent: r.counters.payload_bits_sent,
            encoded_bytes_sent: r.encoded_bytes_sent,
            telemetry_bytes_sent: r.sent.telemetry,
            ack_bytes_sent: r.sent.acks,
            reply_bytes_sent: r.sent.replies,
            published_bytes: r.published_bytes(),
            published_bytes_per_iteration: (run > 0)
                .then(|| r.published_bytes() as f64 / run as f64),
            joined_at: r.joined_at,
            rounds_timed_out: r.rounds_timed_out,
            updates_sent: r.counters.updates_sent,
            updates_received: r.counters.updates_received,
            updates_dropped: r.counters.updates_dropped,
            updates_rejected: r.counters.updates_rejected + r.malformed + r.forged,
            updates_forged: r.forged,
            updates_implausible: r.counters.implausible,
            replica_recoveries: r.counters.recoveries,
            resyncs: r.counters.resyncs,
            bad_samples: r.bad_samples,
            bad_configs: r.bad_configs,
            config_version: r.config_version,
            excluded: r.excluded.iter().map(|k| k + 1).collect(),
            exclusions: r.counters.exclusions,
            compromised: r.compromised,
            cpu_seconds: cpu.map(|d| d.as_secs_f64()),
            cpu_us_per_iteration: cpu
                .filter(|_| run > 0)
                .map(|d| d.as_secs_f64() * 1e6 / run as f64),
        }
    }
}
