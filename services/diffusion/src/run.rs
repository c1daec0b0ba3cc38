//! `diffusion run`: the paper network in-process over zenoh, with a live progress line.
//!
//! One zenoh session in router mode listens on `--zenoh-listen` (default
//! `tcp/127.0.0.1:7447`, docs/contract.md) and the nodes all run on it: each declares its own
//! publishers, subscribers, queryables and liveliness token there, so zenoh delivers their
//! messages to each other in-process (a function call, no TCP: the nodes of one process
//! sharing what zenoh lets them share), and routes every one of them to any outside zenoh
//! session that connects there, which sees every update and telemetry message as it would
//! from separate processes. A client session per node cost about 120 µs of CPU per
//! node-iteration, nearly all of it in the kernel's TCP and in thread wakeups (`perf`). The router's session also observes the
//! telemetry for the progress line, and hosts the control API (`--api`, default
//! `127.0.0.1:8080`; `--no-api` leaves it out), declared before the nodes start so that they
//! fetch their configuration from it, and the rerun dashboard (`--rrd FILE`, or live: a spawned
//! viewer or a served web viewer; `--no-dashboard` leaves it out). Ctrl-C or SIGTERM stops every
//! node, the API and the dashboard cleanly (the recording is flushed).

use std::io::IsTerminal;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{Result, anyhow};
use diffusion_estimator::Scenario;
use diffusion_estimator::sim::db;
use diffusion_node::{Keys, Mode, NodeReport, NodeSpec, run_node};
use diffusion_proto::pb;
use indicatif::{ProgressBar, ProgressStyle};
use prost::Message;

use crate::UsageError;

/// How long the dashboard may take, once the nodes stopped, to log their last telemetry.
const SETTLE_TIMEOUT: Duration = Duration::from_secs(3);

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Built-in scenario (paper-fig3, paper-fig4, frontier, frontier-tracking, frontier-rgg,
    /// resilience) or
    /// a scenario TOML file.
    #[arg(long, default_value = "paper-fig3")]
    scenario: String,
    /// Scheme label within the scenario (default: its first cooperating scheme, `full` for
    /// the paper).
    #[arg(long)]
    scheme: Option<String>,
    /// Seed of the synthetic data and the shared projections (default: the scenario's).
    #[arg(long)]
    seed: Option<u64>,
    /// Stop after this many iterations (default: run until Ctrl-C).
    #[arg(long)]
    iterations: Option<u64>,
    /// Deterministic rounds (reproduces the simulator's trial) instead of free-running.
    #[arg(long)]
    lockstep: bool,
    /// Free-running pace of every node, in Hz (0: as fast as possible).
    #[arg(long, default_value_t = 1000.0)]
    rate_hz: f64,
    /// Network name: the key expressions are diffusion/<network>/...
    #[arg(long, default_value = "paper")]
    network: String,
    /// Zenoh endpoint the in-process network listens on, for outside zenoh clients.
    #[arg(long, default_value = "tcp/127.0.0.1:7447", value_name = "ENDPOINT")]
    zenoh_listen: String,
    /// Address of the control API (REST; port 0 picks a free one, printed at start).
    /// Mutations need `Authorization: Bearer $DIFFUSION_API_TOKEN` when that variable is set.
    #[arg(long, value_name = "ADDR", default_value = diffusion_control::DEFAULT_LISTEN)]
    api: String,
    /// Run without the control API.
    #[arg(long, conflicts_with = "api")]
    no_api: bool,
    /// The live dashboard: a `rerun` viewer on PATH is spawned, else the web viewer is served
    /// from this process (its URL is printed); `--rrd FILE` saves the recording instead.
    #[command(flatten)]
    viewer: crate::dashboard::SinkArgs,
    /// Run without the dashboard.
    #[arg(long, conflicts_with_all = ["rrd", "serve"])]
    no_dashboard: bool,
    /// Red-team testing only: the nodes the scenario's `[attack]` names run the attack. Off
    /// unless given: without it every node is honest whatever the scenario says.
    #[arg(long)]
    red_team_attack: bool,
}

/// The latest telemetry of one node, for the progress line.
#[derive(Debug, Clone, Copy, Default)]
struct Latest {
    seq: u64,
    msd: Option<f64>,
    payload_bits: u64,
}

pub fn run(args: Args) -> Result<()> {
    args.viewer.check()?;
    if !(args.rate_hz.is_finite() && args.rate_hz >= 0.0) {
        return Err(UsageError(format!("--rate-hz must be ≥ 0, got {}", args.rate_hz)).into());
    }
    if args.iterations == Some(0) {
        return Err(UsageError("--iterations must be at least 1".into()).into());
    }
    let scenario = Arc::new(Scenario::load(&args.scenario)?);
    if let Some(attack) = &scenario.attack
        && !args.red_team_attack
    {
        eprintln!(
            "diffusion run: the scenario's [attack] (nodes {:?}) is ignored, every node honest, without --red-team-attack",
            attack.nodes.iter().map(|k| k + 1).collect::<Vec<_>>()
        );
    }
    let scheme = match &args.scheme {
        Some(label) => scenario
            .schemes
            .iter()
            .position(|s| &s.label == label)
            .ok_or_else(|| {
                UsageError(format!(
                    "--scheme {label}: not in scenario `{}` (it has: {})",
                    scenario.name,
                    scenario.labels().join(", ")
                ))
            })?,
        None => scenario
            .schemes
            .iter()
            .position(|s| s.kind.cooperates())
            .ok_or_else(|| UsageError("the scenario has no cooperating scheme".into()))?,
    };
    let seed = args.seed.unwrap_or(scenario.seed);
    crate::shutdown::init_logging();
    let rt = crate::shutdown::runtime()?;
    rt.block_on(run_network(args, scenario, scheme, seed))
}

fn zenoh_config(mode: &str, key: &str, endpoint: &str) -> Result<zenoh::Config> {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: &str| {
        c.insert_json5(k, v)
            .map_err(|e| anyhow!("zenoh config {k}: {e}"))
    };
    set(&mut c, "mode", &format!("{mode:?}"))?;
    set(&mut c, "scouting/multicast/enabled", "false")?;
    set(&mut c, key, &serde_json::to_string(&[endpoint])?)?;
    Ok(c)
}

async fn run_network(args: Args, scenario: Arc<Scenario>, scheme: usize, seed: u64) -> Result<()> {
    let shutdown = crate::shutdown::on_signal();
    let n = scenario.nodes();
    let router = zenoh::open(zenoh_config(
        "router",
        "listen/endpoints",
        &args.zenoh_listen,
    )?)
    .await
    .map_err(|e| {
        anyhow!(
            "cannot listen on {} ({e}); is another `diffusion run` using it? pass --zenoh-listen",
            args.zenoh_listen
        )
    })?;
    // the control API first: the nodes fetch their configuration from it when they start
    let api_stop = shutdown.child_token();
    let api = if args.no_api {
        None
    } else {
        Some(start_api(&router, &args, scenario.clone(), scheme, api_stop.clone()).await?)
    };
    // the dashboard before the nodes too: it sees every iteration from the first
    let dashboard = if args.no_dashboard {
        None
    } else {
        Some(
            crate::dashboard::start(
                &router,
                &args.network,
                scenario.clone(),
                &args.viewer,
                shutdown.child_token(),
            )
            .await?,
        )
    };
    let keys = Keys::new(&args.network);
    let latest: Arc<Mutex<Vec<Latest>>> = Arc::new(Mutex::new(vec![Latest::default(); n]));
    let observer = {
        let latest = latest.clone();
        router
            .declare_subscriber(keys.all_telemetry())
            .callback(move |sample| {
                if let Ok(t) = pb::Telemetry::decode(&*sample.payload().to_bytes()) {
                    let mut l = latest.lock().unwrap_or_else(|e| e.into_inner());
                    if let Some(slot) = (t.sender as usize)
                        .checked_sub(1)
                        .and_then(|i| l.get_mut(i))
                    {
                        *slot = Latest {
                            seq: t.seq,
                            msd: t.msd,
                            payload_bits: t.payload_bits_sent,
                        };
                    }
                }
            })
            .await
            .map_err(|e| anyhow!("zenoh: {e}"))?
    };
    // the nodes' own branch of the cancellation tree: one failing node stops the others
    let nodes_token = shutdown.child_token();
    let mut tasks = Vec::new();
    let cpu_start = diffusion_node::process_cpu_time();
    for index in 0..n {
        let mut spec = NodeSpec::new(args.network.clone(), scenario.clone(), scheme, index, seed);
        spec.iterations = args.iterations;
        spec.red_team = args.red_team_attack;
        spec.mode = if args.lockstep {
            Mode::Lockstep
        } else {
            Mode::FreeRunning {
                rate_hz: (args.rate_hz > 0.0).then_some(args.rate_hz),
            }
        };
        let (s, token) = (router.clone(), nodes_token.child_token());
        tasks.push(tokio::spawn(async move { run_node(&s, spec, token).await }));
    }
    let label = &scenario.schemes[scheme].label;
    let api_line = match &api {
        Some((_, addr, _)) => format!("control API on http://{addr}"),
        None => "no control API".to_string(),
    };
    eprintln!(
        "diffusion run: {} nodes, scheme {label}, {}, zenoh on {} (network `{}`; plaintext, no ACL: for this machine, a deployment uses `diffusion certs` and [security]), {api_line}; Ctrl-C stops",
        n,
        if args.lockstep {
            "lockstep".to_string()
        } else {
            format!("free-running at {} Hz", args.rate_hz)
        },
        args.zenoh_listen,
        args.network
    );
    let bar = match args.iterations {
        Some(total) => ProgressBar::new(total).with_style(
            ProgressStyle::with_template("{bar:30} {pos}/{len} it {msg} [{elapsed_precise}]")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        ),
        None => ProgressBar::new_spinner().with_style(
            ProgressStyle::with_template("{spinner} {pos} it {msg} [{elapsed_precise}]")
                .unwrap_or_else(|_| ProgressStyle::default_spinner()),
        ),
    };
    let plain = !std::io::stderr().is_terminal();
    let mut tick = tokio::time::interval(Duration::from_millis(if plain { 1000 } else { 200 }));
    let all = join_nodes(tasks, &nodes_token);
    tokio::pin!(all);
    let mut last = (0, 0);
    let reports = loop {
        tokio::select! {
            r = &mut all => break r,
            _ = tick.tick() => {
                let line = progress(&latest, &mut last);
                bar.set_position(line.0);
                bar.set_message(line.1.clone());
                if plain {
                    eprintln!("iteration {} {}", line.0, line.1);
                }
            }
        }
    };
    bar.finish_and_clear();
    let cpu = cpu_start
        .zip(diffusion_node::process_cpu_time())
        .map(|(a, b)| b.saturating_sub(a));
    api_stop.cancel();
    // the scheme the network ended on (the control API may have switched it)
    let ended = api
        .as_ref()
        .map(|(_, _, state)| state.current())
        .filter(|c| c.version > 0);
    if let Some((task, _, _)) = api {
        match task.await {
            Ok(Ok(())) => {}
            Ok(Err(e)) => tracing::warn!("control API: {e}"),
            Err(e) => tracing::warn!("control API task: {e}"),
        }
    }
    let dashboard_line = match dashboard {
        Some(d) => Some({
            // the nodes' last telemetry may still be in flight: let it reach the recording
            if let (Ok(reports), false) = (&reports, shutdown.is_cancelled()) {
                let last = reports.iter().map(|r| r.iterations).min().unwrap_or(0);
                if last > 0 && !d.wait_settled(last, SETTLE_TIMEOUT).await {
                    tracing::warn!(
                        "dashboard: iteration {last} not settled within {SETTLE_TIMEOUT:?}; the recording ends earlier"
                    );
                }
            }
            match d.finish().await {
                Ok(report) => crate::dashboard::summary(&report),
                Err(e) => format!("dashboard: {e}"),
            }
        }),
        None => None,
    };
    drop(observer);
    crate::shutdown::close(router).await;
    let reports = reports?;
    let label = match ended {
        Some(c) => format!(
            "{} (configuration version {}, started as {label})",
            c.config.scheme(),
            c.version
        ),
        None => label.clone(),
    };
    print_summary(&label, &reports);
    let node_iterations: u64 = reports.iter().map(|r| r.iterations_run()).sum();
    if let (Some(cpu), true) = (cpu, node_iterations > 0) {
        println!(
            "CPU: {:.2} s of this process while the nodes ran (nodes, router{}{}), {:.1} µs per node-iteration",
            cpu.as_secs_f64(),
            if args.no_api { "" } else { ", control API" },
            if args.no_dashboard { "" } else { ", dashboard" },
            cpu.as_secs_f64() * 1e6 / node_iterations as f64
        );
    }
    if let Some(line) = dashboard_line {
        println!("{line}");
    }
    Ok(())
}

type ApiTask = tokio::task::JoinHandle<Result<(), std::io::Error>>;

/// Binds `--api`, declares the control service on the router's session and serves it until
/// `stop`; the task, the address it listens on and the control state.
async fn start_api(
    router: &zenoh::Session,
    args: &Args,
    scenario: Arc<Scenario>,
    scheme: usize,
    stop: tokio_util::sync::CancellationToken,
) -> Result<(
    ApiTask,
    std::net::SocketAddr,
    diffusion_control::ControlState,
)> {
    let listener = tokio::net::TcpListener::bind(&args.api)
        .await
        .map_err(|e| {
            anyhow!(
                "cannot listen on {} for the control API ({e}); pass --api ADDR or --no-api",
                args.api
            )
        })?;
    let addr = listener.local_addr()?;
    let options = diffusion_control::ApiOptions {
        token: diffusion_control::token_from_env(),
        ..diffusion_control::ApiOptions::default()
    };
    let (state, _nodes) =
        diffusion_control::zenoh_state(router, &args.network, scenario, scheme, options)
            .await
            .map_err(crate::control::serve_error)?;
    let task = tokio::spawn(diffusion_control::serve(listener, state.clone(), stop));
    Ok((task, addr, state))
}

/// `(min iteration over nodes, "network MSD … dB, … bits/node-iteration")`; the bits are
/// those sent since the previous line (`last`: node-iterations and bits then), so a scheme
/// switched through the API shows at once.
fn progress(latest: &Mutex<Vec<Latest>>, last: &mut (u64, u64)) -> (u64, String) {
    let l = latest.lock().unwrap_or_else(|e| e.into_inner());
    let seq = l.iter().map(|x| x.seq).min().unwrap_or(0);
    let msds: Vec<f64> = l.iter().filter_map(|x| x.msd).collect();
    let msd = if msds.is_empty() {
        "—".to_string()
    } else {
        format!("{:.2} dB", db(msds.iter().sum::<f64>() / msds.len() as f64))
    };
    let iterations: u64 = l.iter().map(|x| x.seq).sum();
    let bits: u64 = l.iter().map(|x| x.payload_bits).sum();
    let (di, dbits) = (
        iterations.saturating_sub(last.0),
        bits.saturating_sub(last.1),
    );
    let per = if di > 0 {
        dbits as f64 / di as f64
    } else {
        0.0
    };
    if di > 0 {
        *last = (iterations, bits);
    }
    (
        seq,
        format!("network MSD {msd}, {per:.1} bits/node-iteration"),
    )
}

/// How long the other nodes may take to stop once one failed, before they are abandoned.
const STOP_OTHERS_TIMEOUT: Duration = Duration::from_secs(5);

/// Waits for every node task, in the order they finish: the first that fails (an error, or a
/// panic) is the error at once, naming the node, and `stop` is cancelled so that the others
/// stop too (waited for up to [`STOP_OTHERS_TIMEOUT`]); otherwise every report, by node.
async fn join_nodes<T, E>(
    tasks: Vec<tokio::task::JoinHandle<Result<T, E>>>,
    stop: &tokio_util::sync::CancellationToken,
) -> Result<Vec<T>>
where
    T: Send + 'static,
    E: std::error::Error + Send + Sync + 'static,
{
    let mut out: Vec<Option<T>> = (0..tasks.len()).map(|_| None).collect();
    let mut pending = tokio::task::JoinSet::new();
    for (i, t) in tasks.into_iter().enumerate() {
        pending.spawn(async move { (i, t.await) });
    }
    while let Some(next) = pending.join_next().await {
        // the wrapper only awaits a handle: it cannot panic, and nothing aborts it
        let Ok((i, joined)) = next else { continue };
        let failure = match joined {
            Ok(Ok(report)) => {
                out[i] = Some(report);
                continue;
            }
            Ok(Err(e)) => anyhow::Error::new(e).context(format!("node {} failed", i + 1)),
            Err(e) => anyhow!("node {} failed: its task {e}", i + 1),
        };
        stop.cancel();
        let drained = tokio::time::timeout(STOP_OTHERS_TIMEOUT, async {
            while pending.join_next().await.is_some() {}
        });
        if drained.await.is_err() {
            tracing::warn!("the other nodes did not stop within {STOP_OTHERS_TIMEOUT:?}");
        }
        return Err(failure);
    }
    Ok(out.into_iter().flatten().collect())
}

fn print_summary(label: &str, reports: &[NodeReport]) {
    let msds: Vec<f64> = reports.iter().filter_map(|r| r.msd).collect();
    // the iterations each node ran (a node that joined a running network ran fewer than its
    // last iteration's number)
    let iterations: u64 = reports.iter().map(|r| r.iterations_run()).sum();
    let bits: u64 = reports.iter().map(|r| r.counters.payload_bits_sent).sum();
    let bytes: u64 = reports.iter().map(|r| r.encoded_bytes_sent).sum();
    let published: u64 = reports.iter().map(|r| r.published_bytes()).sum();
    let telemetry: u64 = reports.iter().map(|r| r.sent.telemetry).sum();
    let messages: u64 = reports.iter().map(|r| r.counters.updates_sent).sum();
    let resyncs: u64 = reports.iter().map(|r| r.counters.resyncs).sum();
    let dropped: u64 = reports.iter().map(|r| r.counters.updates_dropped).sum();
    let per = |x: u64| {
        if iterations > 0 {
            x as f64 / iterations as f64
        } else {
            0.0
        }
    };
    if !msds.is_empty() {
        println!(
            "{label}: network MSD {:.2} dB after {} iterations per node (min {}), {:.1} payload bits and {:.2} bytes published per node-iteration (updates and keyframes {:.2}, telemetry {:.2}, acks {:.3}), {:.3} update messages per node-iteration, {dropped} updates lost, {resyncs} resyncs",
            db(msds.iter().sum::<f64>() / msds.len() as f64),
            iterations / reports.len().max(1) as u64,
            reports.iter().map(|r| r.iterations).min().unwrap_or(0),
            per(bits),
            per(published),
            per(bytes),
            per(telemetry),
            per(published - bytes - telemetry),
            per(messages),
        );
    }
    for r in reports {
        println!(
            "  node {}: {} iterations, MSD {}, {} updates received, {} resyncs",
            r.index + 1,
            r.iterations,
            r.msd
                .map(|m| format!("{:.2} dB", db(m)))
                .unwrap_or_else(|| "—".into()),
            r.counters.updates_received,
            r.counters.resyncs
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tokio_util::sync::CancellationToken;

    /// Node 3 fails after 10 ms while nodes 1 and 2 would run for an hour: the failure is the
    /// answer at once (not after node 1), it names node 3, and the others were stopped.
    #[tokio::test]
    async fn a_failed_node_is_reported_at_once_and_stops_the_others() {
        let stop = CancellationToken::new();
        let long = |token: CancellationToken| {
            tokio::spawn(async move {
                tokio::select! {
                    _ = tokio::time::sleep(Duration::from_secs(3600)) => Ok(1u64),
                    _ = token.cancelled() => Ok(2u64),
                }
            })
        };
        let failing = tokio::spawn(async {
            tokio::time::sleep(Duration::from_millis(10)).await;
            Err(diffusion_node::NodeError::NeighboursAbsent {
                missing: vec![2, 4],
                waited: Duration::from_secs(30),
            })
        });
        let tasks = vec![long(stop.child_token()), long(stop.child_token()), failing];
        let started = std::time::Instant::now();
        let e = join_nodes(tasks, &stop).await.unwrap_err();
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "{:?}",
            started.elapsed()
        );
        assert!(stop.is_cancelled());
        let line = format!("{e:#}");
        assert!(
            line.starts_with("node 3 failed: neighbours [2, 4]"),
            "{line}"
        );
    }

    #[tokio::test]
    async fn every_report_in_node_order_when_none_fails() {
        let stop = CancellationToken::new();
        let tasks: Vec<tokio::task::JoinHandle<Result<usize, diffusion_node::NodeError>>> = (0..4)
            .map(|i| {
                tokio::spawn(async move {
                    tokio::time::sleep(Duration::from_millis(40 - 10 * i as u64)).await;
                    Ok(i)
                })
            })
            .collect();
        assert_eq!(join_nodes(tasks, &stop).await.unwrap(), vec![0, 1, 2, 3]);
        assert!(!stop.is_cancelled());
    }
}
