//! # diffusion-node
//!
//! A node service: its protocol beside [`NodeCore`] (`protocol`: which updates are applied,
//! held or refused, who counts live, which configuration runs; sans-IO and unit-tested), and
//! the async shell that feeds it, which moves bytes and time and nothing else. Each node has
//! its own zenoh session and, under the key-expression prefix `diffusion/<network>/` (see
//! [`Keys`]):
//!
//! | key | what |
//! |---|---|
//! | `node/<k>/update` | publishes its compressed updates ([`WireUpdate`](diffusion_proto::WireUpdate)) |
//! | `node/<k>/state` | queryable: its replica snapshot (latest, or `?seq=t`), for resync |
//! | `node/<k>/telemetry` | publishes its telemetry |
//! | `node/<k>/samples` | with the `samples` source: observations from an external process |
//! | `alive/<k>` | liveliness token while it runs |
//! | `config` | subscribes to the control service's `NetworkConfig` versions (and queries it at start) |
//! | `node/<k>/ack` | publishes a `ConfigAck` when it switched to a new version |
//!
//! Two modes ([`Mode`]):
//! - **lockstep**: round `t` waits until every live neighbour's update `t` arrived or the round
//!   times out; a neighbour whose update is missing or out of order is resynced from its
//!   `state` queryable before combining, so with the same seed a lockstep run reproduces the
//!   simulator's trial exactly, loss or not.
//! - **free-running**: each node iterates at its data rate and combines with the latest
//!   reconstructions; a gap triggers an asynchronous resync (updates are held meanwhile and
//!   replayed after it), and keyframes every K updates repair replicas without a query.
//!
//! Neighbours whose liveliness token goes away (or, free-running, that fall silent) are left
//! out of the combination with the weights renormalized; a restarted neighbour is followed
//! from its update 1 again.
//!
//! Runtime reconfiguration: a `NetworkConfig` is checked against the node's graph and added
//! to its core (the neighbours' updates of that version decode from then on, and the ones
//! held for it are applied); the node switches to the newest version at its next iteration
//! boundary, acknowledges it, and its updates and telemetry carry the new version. Every
//! node subscribes to all its graph neighbours whatever its scheme, and a `no-cooperation`
//! node sends empty heartbeat updates, so a scheme switch needs no new declarations.

mod config;
mod cpu;
mod free_running;
mod hooks;
mod links;
mod lockstep;
pub mod loopback;
mod progress;
mod protocol;
mod reporting;
pub mod revocation;
pub mod router_link;
pub mod security;
mod shell;
mod source;
mod warnings;

use std::sync::Arc;
use std::time::Duration;

use diffusion_estimator::Scenario;
use diffusion_estimator::limits::InputLimits;
use diffusion_estimator::node::{NodeCore, NodeCounters};
use thiserror::Error;
use tokio_util::sync::CancellationToken;
use zenoh::Session;

pub use config::{
    ConfigFileError, DEPLOYMENT_RESILIENCE, NetworkFile, ResilienceSetting, SecuritySection,
    ZenohSection, starting_from,
};
pub use cpu::process_cpu_time;
pub use diffusion_proto::Keys;
pub use hooks::{Hooks, Inspection, ReplicaState};
pub use links::SentBytes;
pub use progress::{Progress, ProgressSnapshot};
pub use source::{Observation, SourceError, SourceSpec, csv_path_for, load_csv};

/// What can stop a node.
#[derive(Debug, Error)]
pub enum NodeError {
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("neighbours {missing:?} did not come alive within {waited:?}")]
    NeighboursAbsent {
        missing: Vec<usize>,
        waited: Duration,
    },
    #[error(transparent)]
    Source(#[from] SourceError),
    #[error("node {id} is not in the network (ids are 1..={nodes})")]
    NoSuchNode { id: usize, nodes: usize },
    #[error("scheme index {index} is not in the scenario (it has {schemes})")]
    NoSuchScheme { index: usize, schemes: usize },
    #[error("the scenario's attack cannot run on this node: {0}")]
    Attack(diffusion_estimator::ConfigError),
}

pub(crate) fn zenoh_err(e: impl std::fmt::Display) -> NodeError {
    NodeError::Zenoh(e.to_string())
}

/// How a node paces its iterations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Mode {
    /// Deterministic rounds with the neighbours.
    Lockstep,
    /// At its own data rate: `rate_hz` for the synthetic and CSV sources (`None`: as fast as
    /// it can), or as samples arrive.
    FreeRunning { rate_hz: Option<f64> },
}

/// How one node runs. [`NodeSpec::new`] gives the defaults.
#[derive(Debug, Clone)]
pub struct NodeSpec {
    /// The key-expression prefix is `diffusion/<network>/`.
    pub network: String,
    pub scenario: Arc<Scenario>,
    /// Index of the scheme in the scenario.
    pub scheme: usize,
    /// 0-based node index.
    pub index: usize,
    pub seed: u64,
    /// Stop after this many iterations (`None`: until shut down, or the CSV ends).
    pub iterations: Option<u64>,
    pub mode: Mode,
    pub source: SourceSpec,
    /// `w_o` of external data, when known, for the MSD in telemetry.
    pub target: Option<Vec<f64>>,
    /// A keyframe every this many updates of a stateful scheme (0: never).
    pub keyframe_every: u64,
    /// Telemetry reports per second under version 0 (and after the last iteration); a
    /// configuration from the control service may give another rate.
    pub telemetry_hz: f64,
    /// How long a lockstep round waits for the neighbours' updates and resyncs.
    pub round_timeout: Duration,
    /// How long to wait for every neighbour to come alive before starting (lockstep: an
    /// error after it; free-running: starts anyway).
    pub startup_timeout: Duration,
    /// Free-running: a neighbour not heard of for this long counts as gone.
    pub stale_after: Duration,
    /// What the node accepts from its neighbours (values, seq and version jumps).
    pub limits: InputLimits,
    /// A test harness's fault injection and inspection ([`Hooks`]; none by default, and
    /// none in production).
    pub hooks: Option<Arc<dyn Hooks>>,
    /// Updated every iteration, for in-process health checks (none by default).
    pub progress: Option<Arc<Progress>>,
    /// Red-team runs only: run the scenario's `[attack]` if it names this node (off by
    /// default: a node is honest unless told otherwise).
    pub red_team: bool,
    /// When the node's certificate expires (secured deployments), told in its telemetry so
    /// that the control service shows it (none by default).
    pub certificate_expires: Option<std::time::SystemTime>,
}

impl NodeSpec {
    /// Node `index` (0-based) of `scenario`'s scheme `scheme`: free-running at 1000 Hz on the
    /// synthetic source, keyframes every 100 updates, until shut down.
    pub fn new(
        network: impl Into<String>,
        scenario: Arc<Scenario>,
        scheme: usize,
        index: usize,
        seed: u64,
    ) -> Self {
        Self {
            network: network.into(),
            scenario,
            scheme,
            index,
            seed,
            iterations: None,
            mode: Mode::FreeRunning {
                rate_hz: Some(1000.0),
            },
            source: SourceSpec::Synthetic,
            target: None,
            keyframe_every: 100,
            telemetry_hz: diffusion_proto::telemetry::DEFAULT_TELEMETRY_HZ,
            round_timeout: Duration::from_secs(2),
            startup_timeout: Duration::from_secs(10),
            stale_after: Duration::from_secs(2),
            limits: InputLimits::default(),
            hooks: None,
            progress: None,
            red_team: false,
            certificate_expires: None,
        }
    }
}

/// What a node reports when it stops.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeReport {
    /// 0-based.
    pub index: usize,
    pub iterations: u64,
    pub estimate: Vec<f64>,
    /// `None` when the node does not know `w_o`.
    pub msd: Option<f64>,
    pub counters: NodeCounters,
    /// Received messages that did not decode.
    pub malformed: u64,
    /// Updates refused for naming another sender than their key's, or for carrying more
    /// values than the dimension allows.
    pub forged: u64,
    /// Update messages of revoked neighbours, dropped unread.
    pub revoked: u64,
    /// Observations refused or lost (wrong dimension, not finite, queue full).
    pub bad_samples: u64,
    /// Update messages published, keyframes included, in bytes.
    pub encoded_bytes_sent: u64,
    /// What else it published (telemetry, acks) and answered (state, configuration).
    pub sent: SentBytes,
    /// Telemetry reports published (an observer that missed none received as many).
    pub telemetry_reports: u64,
    /// Configuration messages refused (malformed, or not fitting this node).
    pub bad_configs: u64,
    /// The configuration version it ran last.
    pub config_version: u64,
    /// 0, or the round it joined a running lockstep network at: it ran `iterations - joined_at`
    /// iterations (the per-iteration figures divide by that).
    pub joined_at: u64,
    /// Lockstep: rounds that ended without the update or state of a neighbour that was still
    /// live (the round timeout ran out; a neighbour that left meanwhile does not count).
    pub rounds_timed_out: u64,
    /// The neighbours (0-based) its last combination left out (the resilient combination;
    /// `counters.exclusions` sums them over its iterations).
    pub excluded: Vec<usize>,
    /// Whether it ran an attack (red-team runs, [`NodeSpec::red_team`]).
    pub compromised: bool,
}

impl NodeReport {
    /// Every message payload byte the node published: updates (keyframes included),
    /// telemetry and acks (what a subscriber to `diffusion/**` receives of it).
    pub fn published_bytes(&self) -> u64 {
        self.encoded_bytes_sent + self.sent.telemetry + self.sent.acks
    }

    /// Iterations it ran (fewer than `iterations` when it joined a running network).
    pub fn iterations_run(&self) -> u64 {
        self.iterations.saturating_sub(self.joined_at)
    }
}

/// Runs one node until its iterations are done, its data ends, or `shutdown`.
pub async fn run_node(
    session: &Session,
    spec: NodeSpec,
    shutdown: CancellationToken,
) -> Result<NodeReport, NodeError> {
    let nodes = spec.scenario.nodes();
    if spec.index >= nodes {
        return Err(NodeError::NoSuchNode {
            id: spec.index + 1,
            nodes,
        });
    }
    let schemes = spec.scenario.schemes.len();
    if spec.scheme >= schemes {
        return Err(NodeError::NoSuchScheme {
            index: spec.scheme,
            schemes,
        });
    }
    let mut core = NodeCore::new(&spec.scenario, spec.scheme, spec.index, spec.seed);
    core.set_limits(spec.limits);
    let feed = match &spec.source {
        SourceSpec::Synthetic => Feed::Synthetic,
        SourceSpec::Samples => {
            core.set_target(spec.target.clone());
            Feed::Samples
        }
        SourceSpec::Csv(pattern) => {
            core.set_target(spec.target.clone());
            let path = csv_path_for(pattern, spec.index + 1);
            Feed::Csv {
                rows: load_csv(&path, core.dimension())?,
                next: 0,
            }
        }
    };
    if spec.red_team
        && let Some(attack) = &spec.scenario.attack
        && core
            .compromise(attack, spec.seed)
            .map_err(NodeError::Attack)?
    {
        tracing::warn!(
            node = spec.index + 1,
            model = %attack.model,
            start = attack.start,
            "red team: this node runs the scenario's attack"
        );
    }
    // every graph neighbour, whatever the scheme: the control service may switch it at runtime
    let neighbours: Vec<usize> = spec.scenario.topology.neighbours(spec.index).to_vec();
    let (links, queues) = links::Links::declare(
        session,
        Keys::new(&spec.network),
        spec.index,
        neighbours,
        matches!(feed, Feed::Samples),
    )
    .await?;
    let mut shell = shell::Shell::new(
        core,
        links,
        spec.scenario.clone(),
        spec.hooks.clone(),
        spec.keyframe_every,
        spec.telemetry_hz,
    );
    shell.progress = spec.progress.clone();
    shell.certificate_expires_unix = spec
        .certificate_expires
        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map_or(0, |d| d.as_secs());
    shell.stopping = shutdown.clone();
    shell.finish_at = spec.iterations;
    match spec.mode {
        Mode::Lockstep => lockstep::run(session, &spec, shell, queues, feed, shutdown).await,
        Mode::FreeRunning { rate_hz } => {
            free_running::run(session, &spec, rate_hz, shell, queues, feed, shutdown).await
        }
    }
}

/// Where the loop takes its observations.
pub(crate) enum Feed {
    /// The core draws them.
    Synthetic,
    /// From the `samples` queue.
    Samples,
    Csv {
        rows: Vec<Observation>,
        next: usize,
    },
}
