//! The running dashboard: zenoh subscriptions → [`Inbox`] → one logging thread → rerun.
//!
//! Why a thread and not a tokio task: logging is CPU-bound synchronous work, and rerun's
//! "current time" (`set_time_sequence`) is thread-local, so one dedicated thread owns the
//! [`Logger`] and the recording from start to finish. The zenoh callbacks never wait for it
//! (see [`crate::inbox`]). The thread wakes at least every [`TICK`] for its timers: the join
//! grace of `network/msd_db`, nodes gone silent, the topology colours, the diagnostics.

use std::net::{IpAddr, Ipv4Addr};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use diffusion_estimator::Scenario;
use diffusion_proto::Keys;
use diffusion_proto::WireConfig;
use rerun::sink::MemorySinkStorage;
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;
use zenoh::Session;
use zenoh::pubsub::Subscriber;
use zenoh::sample::SampleKind;

use crate::error::zenoh_err;
use crate::inbox::{Event, Inbox, wall_now};
use crate::logger::Logger;
use crate::policy::Policy;
use crate::sink::{self, Sink};
use crate::{DashboardError, LoggerStats};

/// The logging thread's longest sleep.
pub(crate) const TICK: Duration = Duration::from_millis(100);
/// How often `diagnostics/*` is logged (when it changed).
const DIAGNOSTICS_EVERY: Duration = Duration::from_millis(500);
/// How long the start-up query for the current configuration waits for the control service.
const CONFIG_QUERY_TIMEOUT: Duration = Duration::from_secs(2);
/// Bound on flushing a streaming sink at the end (a viewer that went away must not hang us).
const FLUSH_TIMEOUT: Duration = Duration::from_secs(5);

/// What to watch and where to show it. [`DashboardSpec::new`] gives the defaults.
#[derive(Debug, Clone)]
pub struct DashboardSpec {
    /// The key-expression prefix is `diffusion/<network>/`.
    pub network: String,
    /// The network's scenario: its nodes, dimension `m` and graph.
    pub scenario: Arc<Scenario>,
    pub sink: Sink,
    /// How the dashboard keeps up (see [`crate::policy`]).
    pub policy: Policy,
    /// Address the served web viewer and gRPC server bind ([`Sink::Serve`], and [`Sink::Auto`]
    /// when it serves): 127.0.0.1 by default; `0.0.0.0` to be reachable from other machines.
    pub bind_ip: IpAddr,
    /// Where [`Sink::Auto`] and [`Sink::Spawn`] look for `rerun` (`PATH`-like; `None`: the
    /// process's `PATH`).
    pub viewer_search_path: Option<std::ffi::OsString>,
}

impl DashboardSpec {
    /// The policy for a live viewer of the scenario's size ([`Policy::for_nodes`]; a file or
    /// memory sink keeps every point, [`Policy::default`]), bound to 127.0.0.1, viewer looked
    /// up on `PATH`.
    pub fn new(network: impl Into<String>, scenario: Arc<Scenario>, sink: Sink) -> Self {
        let policy = match sink {
            Sink::Rrd(_) | Sink::Memory => Policy::default(),
            Sink::Auto | Sink::Spawn | Sink::Serve { .. } => Policy::for_nodes(scenario.nodes()),
        };
        Self {
            network: network.into(),
            policy,
            scenario,
            sink,
            bind_ip: IpAddr::V4(Ipv4Addr::LOCALHOST),
            viewer_search_path: None,
        }
    }
}

/// What the dashboard did so far. Once it finished, every telemetry message received is
/// accounted for: `received == malformed + logged + decimated + repeated`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DashboardStats {
    /// Telemetry messages received from zenoh.
    pub received: u64,
    /// Refused: not protobuf, over `MAX_MESSAGE_BYTES`, not a node of the scenario, iteration
    /// 0, wrong dimension, NaN or infinite values.
    pub malformed: u64,
    /// Reports whose per-node series were logged.
    pub logged: u64,
    /// Valid reports whose per-node series were not logged: coalesced in the queue or thinned
    /// (see [`crate::policy`]).
    pub decimated: u64,
    /// Reports of an iteration already logged for that node (a free-running node re-reports
    /// its last iteration when it stops).
    pub repeated: u64,
    /// Values logged to `network/msd_db`.
    pub network_points: u64,
    /// The last iteration logged to `network/msd_db`.
    pub last_iteration: Option<u64>,
    /// Configuration versions logged to `events/config`.
    pub config_versions: u64,
    /// Configuration messages refused (malformed) and events lost to a full event queue.
    pub events_refused: u64,
    /// Rerun log calls that failed.
    pub log_errors: u64,
}

/// The final accounting, and which sink was used (what [`Sink::Auto`] chose).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DashboardReport {
    pub stats: DashboardStats,
    pub sink: Sink,
    /// The web viewer URL, when it was served.
    pub url: Option<String>,
}

/// A running dashboard. [`Dashboard::finish`] stops it; dropping it without finishing stops
/// the subscriptions and lets the logging thread finish in the background.
pub struct Dashboard {
    sink: Sink,
    url: Option<String>,
    grpc_url: Option<String>,
    memory: Option<MemorySinkStorage>,
    inbox: Arc<Inbox>,
    shared: Arc<Mutex<LoggerSnapshot>>,
    thread: Option<std::thread::JoinHandle<LoggerSnapshot>>,
    subscribers: Vec<Subscriber<()>>,
    tasks: Vec<JoinHandle<()>>,
    /// Keeps the served web viewer up.
    _web_server: Option<Box<dyn std::any::Any + Send>>,
}

/// What the logging thread publishes after every batch.
type LoggerSnapshot = LoggerStats;

impl Dashboard {
    /// Opens the sink, subscribes to every node's telemetry, liveliness and the configuration
    /// on `session`, asks the control service for the current configuration, and logs until
    /// `shutdown` is cancelled or [`Dashboard::finish`]. Needs a multi-thread tokio runtime
    /// (zenoh).
    pub async fn start(
        session: &Session,
        spec: DashboardSpec,
        shutdown: CancellationToken,
    ) -> Result<Self, DashboardError> {
        let nodes = spec.scenario.nodes();
        if nodes == 0 {
            return Err(DashboardError::NoNodes);
        }
        let policy = spec.policy.sanitized();
        let opened = {
            let (sink, network, bind, search) = (
                spec.sink.clone(),
                spec.network.clone(),
                spec.bind_ip,
                spec.viewer_search_path.clone(),
            );
            // spawning a viewer or starting servers blocks briefly
            tokio::task::spawn_blocking(move || {
                sink::open(&sink, &network, nodes, bind, search.as_deref())
            })
            .await
            .map_err(|e| DashboardError::Thread(e.to_string()))??
        };
        if let Some(url) = &opened.url {
            tracing::info!("dashboard: open {url} in a browser (the rerun web viewer)");
        }
        let inbox = Arc::new(Inbox::new(policy.queue_capacity, nodes));
        let shared = Arc::new(Mutex::new(LoggerSnapshot::default()));
        let logger = Logger::new(opened.rec.clone(), &spec.scenario, &policy);
        let thread = {
            let (inbox, shared, sink) = (inbox.clone(), shared.clone(), opened.sink.clone());
            let rec = opened.rec;
            std::thread::Builder::new()
                .name("dashboard-logger".into())
                .spawn(move || {
                    let snapshot = run_logger(logger, &inbox, &shared, &policy);
                    close_recording(&rec, &sink);
                    snapshot
                })
                .map_err(|e| DashboardError::Thread(e.to_string()))?
        };
        let mut dashboard = Self {
            sink: opened.sink,
            url: opened.url,
            grpc_url: opened.grpc_url,
            memory: opened.memory,
            inbox: inbox.clone(),
            shared,
            thread: Some(thread),
            subscribers: Vec::new(),
            tasks: Vec::new(),
            _web_server: opened.web_server,
        };
        if let Err(e) = dashboard.subscribe(session, &spec.network, shutdown).await {
            dashboard.inbox.close();
            return Err(e);
        }
        Ok(dashboard)
    }

    async fn subscribe(
        &mut self,
        session: &Session,
        network: &str,
        shutdown: CancellationToken,
    ) -> Result<(), DashboardError> {
        let keys = Keys::new(network);
        let inbox = self.inbox.clone();
        let node_keys = keys.clone();
        self.subscribers.push(
            session
                .declare_subscriber(keys.all_telemetry())
                .callback(move |sample| {
                    // a report counts only under its own sender's key
                    let key_id = node_keys.node_id(sample.key_expr().as_str());
                    inbox.push_bytes_from(key_id, &sample.payload().to_bytes(), wall_now());
                })
                .await
                .map_err(zenoh_err)?,
        );
        let inbox = self.inbox.clone();
        self.subscribers.push(
            session
                .declare_subscriber(keys.config())
                .callback(move |sample| push_config(&inbox, &sample.payload().to_bytes()))
                .await
                .map_err(zenoh_err)?,
        );
        let (inbox, alive_keys) = (self.inbox.clone(), keys.clone());
        self.subscribers.push(
            session
                .liveliness()
                .declare_subscriber(keys.all_alive())
                .history(true)
                .callback(move |sample| {
                    if let Some(node) = alive_keys.alive_id(sample.key_expr().as_str()) {
                        inbox.push_event(Event::Alive {
                            node,
                            alive: sample.kind() == SampleKind::Put,
                        });
                    }
                })
                .await
                .map_err(zenoh_err)?,
        );
        // the version in force now (the control service is also the config's queryable)
        let (inbox, query_session) = (self.inbox.clone(), session.clone());
        self.tasks.push(tokio::spawn(async move {
            let replies = match query_session
                .get(keys.config())
                .timeout(CONFIG_QUERY_TIMEOUT)
                .await
            {
                Ok(replies) => replies,
                Err(e) => {
                    tracing::debug!("dashboard: config query failed: {e}");
                    return;
                }
            };
            while let Ok(reply) = replies.recv_async().await {
                if let Ok(sample) = reply.into_result() {
                    push_config(&inbox, &sample.payload().to_bytes());
                }
            }
        }));
        let inbox = self.inbox.clone();
        self.tasks.push(tokio::spawn(async move {
            shutdown.cancelled().await;
            inbox.close();
        }));
        Ok(())
    }

    /// The resolved sink (what [`Sink::Auto`] chose).
    pub fn sink(&self) -> &Sink {
        &self.sink
    }

    /// The web viewer URL to open, when the viewer is served from this process.
    pub fn url(&self) -> Option<String> {
        self.url.clone()
    }

    /// Where a viewer connects (`rerun+http://…/proxy`, e.g. `rerun --connect URL`), for the
    /// served and spawned sinks.
    pub fn grpc_url(&self) -> Option<String> {
        self.grpc_url.clone()
    }

    /// The in-memory recording ([`Sink::Memory`]); it stays readable after
    /// [`Dashboard::finish`].
    pub fn memory(&self) -> Option<MemorySinkStorage> {
        self.memory.clone()
    }

    /// What the dashboard did so far (the logger's part as of its last batch).
    pub fn stats(&self) -> DashboardStats {
        let snapshot = *self.shared.lock().unwrap_or_else(|e| e.into_inner());
        stats(&self.inbox, &snapshot)
    }

    /// Waits until `network/msd_db` has been logged through `iteration`, or `timeout` passed;
    /// true when it was. A caller that knows where the nodes stopped calls this before
    /// [`Dashboard::finish`]: the nodes' last telemetry may still be in flight when their
    /// tasks end, and finishing at once would leave the last iterations out of the recording.
    pub async fn wait_settled(&self, iteration: u64, timeout: Duration) -> bool {
        let deadline = tokio::time::Instant::now() + timeout;
        loop {
            if self.stats().last_iteration.is_some_and(|t| t >= iteration) {
                return true;
            }
            if tokio::time::Instant::now() >= deadline {
                return false;
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }

    /// Stops the subscriptions, logs what is still queued, flushes the sink (an `.rrd` file is
    /// complete on disk when this returns; served viewers stop) and gives the final accounting.
    pub async fn finish(mut self) -> Result<DashboardReport, DashboardError> {
        for subscriber in std::mem::take(&mut self.subscribers) {
            if let Err(e) = subscriber.undeclare().await {
                tracing::debug!("dashboard: undeclaring a subscriber: {e}");
            }
        }
        for task in std::mem::take(&mut self.tasks) {
            task.abort();
        }
        self.inbox.close();
        let thread = self.thread.take();
        let snapshot = match thread {
            Some(handle) => tokio::task::spawn_blocking(move || handle.join())
                .await
                .map_err(|e| DashboardError::Thread(e.to_string()))?
                .map_err(|_| DashboardError::Thread("the logging thread panicked".into()))?,
            None => *self.shared.lock().unwrap_or_else(|e| e.into_inner()),
        };
        let stats = stats(&self.inbox, &snapshot);
        if stats.decimated > 0 {
            tracing::warn!(
                "dashboard: {} of {} telemetry reports were decimated (not logged per node; see diagnostics/decimated)",
                stats.decimated,
                stats.received
            );
        }
        Ok(DashboardReport {
            stats,
            sink: self.sink.clone(),
            url: self.url.clone(),
        })
    }
}

impl Drop for Dashboard {
    fn drop(&mut self) {
        // a dashboard dropped without finish(): let the thread drain and close the sink
        self.inbox.close();
        for task in &self.tasks {
            task.abort();
        }
    }
}

fn push_config(inbox: &Inbox, bytes: &[u8]) {
    match WireConfig::decode(bytes) {
        Ok(config) => inbox.push_event(Event::Config(config)),
        Err(e) => {
            tracing::debug!("dashboard: configuration refused: {e}");
            inbox.count_refused_event();
        }
    }
}

/// The inbox's counters are current, the logger's as of its last batch: while it runs, the
/// difference is what is in flight.
fn stats(inbox: &Inbox, s: &LoggerStats) -> DashboardStats {
    DashboardStats {
        received: inbox.received(),
        malformed: inbox.malformed() + s.refused,
        logged: s.logged,
        decimated: inbox.overflowed() + s.thinned,
        repeated: s.repeated,
        network_points: s.network_points,
        last_iteration: s.last_iteration,
        config_versions: s.config_versions,
        events_refused: inbox.events_dropped() + inbox.events_refused(),
        log_errors: s.log_errors,
    }
}

/// The logging thread: batches until the inbox is closed and drained.
fn run_logger(
    mut logger: Logger,
    inbox: &Inbox,
    shared: &Mutex<LoggerSnapshot>,
    policy: &Policy,
) -> LoggerSnapshot {
    let mut last_seen: Vec<Option<Instant>> = vec![None; logger.nodes()];
    let mut first_report: Option<Instant> = None;
    let mut diagnostics_at = Instant::now();
    let mut warned = false;
    let publish = |logger: &Logger| {
        let snapshot = logger.stats();
        *shared.lock().unwrap_or_else(|e| e.into_inner()) = snapshot;
        snapshot
    };
    while let Some(batch) = inbox.take(TICK) {
        let now = Instant::now();
        let wall = wall_now();
        for event in batch.events {
            match event {
                Event::Config(config) => {
                    logger.config(&config, wall);
                }
                Event::Alive { node, alive: false } => {
                    logger.node_left(node, "its liveliness token went away", wall);
                }
                Event::Alive { alive: true, .. } => {}
            }
        }
        for report in &batch.reports {
            let k = report.telemetry.sender as usize;
            if let Some(seen) = k.checked_sub(1).and_then(|i| last_seen.get_mut(i)) {
                *seen = Some(now);
                first_report.get_or_insert(now);
            }
            logger.telemetry(&report.telemetry, report.wall);
        }
        if !logger.network_armed()
            && first_report.is_some_and(|at| now.duration_since(at) >= policy.join_grace)
        {
            logger.arm_network(wall);
        }
        for k in logger.live_nodes() {
            if let Some(Some(at)) = last_seen.get(k - 1)
                && now.duration_since(*at) >= policy.stale_after
            {
                logger.node_left(
                    k,
                    &format!("silent for {:.1} s", policy.stale_after.as_secs_f64()),
                    wall,
                );
            }
        }
        logger.set_upstream(inbox.overflowed(), inbox.malformed());
        logger.refresh_topology(wall);
        if now.duration_since(diagnostics_at) >= DIAGNOSTICS_EVERY {
            logger.log_diagnostics(wall);
            diagnostics_at = now;
        }
        if !warned && logger.decimated() > 0 {
            warned = true;
            tracing::warn!(
                "dashboard: decimating telemetry ({} reports so far): the logger is behind (queue of {} full) or thinning (node_every = {}); counted in diagnostics/decimated",
                logger.decimated(),
                policy.queue_capacity,
                policy.node_every
            );
        }
        publish(&logger);
    }
    logger.set_upstream(inbox.overflowed(), inbox.malformed());
    logger.finish(wall_now());
    publish(&logger)
}

/// Makes what the recording holds durable: flushed to a streaming sink (bounded), the `.rrd`
/// footer written.
fn close_recording(rec: &rerun::RecordingStream, sink: &Sink) {
    if let Err(e) = rec.flush_with_timeout(FLUSH_TIMEOUT) {
        tracing::warn!("dashboard: flushing the recording: {e}");
    }
    if matches!(sink, Sink::Rrd(_)) {
        rec.finalize_deferred_sinks();
    }
}
