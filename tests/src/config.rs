//! How to run a harness: [`HarnessConfig`] (the nodes' settings, the links, the faults, the
//! control service, security) and [`LinkPlan`] (which nodes get a direct zenoh link).

use std::sync::Arc;
use std::time::Duration;

use diffusion_control::ApiOptions;
use diffusion_estimator::Scenario;
use diffusion_node::Mode;

use crate::Faults;

/// The harness's telemetry rate: faster than a deployment's default (2 Hz), so that tests
/// that wait for a node's next report wait 50 ms, not 500.
pub const HARNESS_TELEMETRY_HZ: f64 = 20.0;

/// Which nodes get a direct zenoh link (every node is linked to the observer).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LinkPlan {
    /// Every pair of nodes.
    #[default]
    Clique,
    /// Graph neighbours only: all a node needs, since it exchanges only with them.
    Neighbours,
    /// No links: every node runs on the observer's session (one process's nodes sharing what
    /// zenoh lets them share; an outside client connected to the observer still sees every
    /// message). Not with [`HarnessConfig::security`], where every node is its own identity.
    Shared,
}

/// How to run the network. [`HarnessConfig::new`] gives the defaults; the fields mirror
/// [`NodeSpec`](diffusion_node::NodeSpec)'s and apply to every node.
#[derive(Debug, Clone)]
pub struct HarnessConfig {
    /// Key-expression prefix `diffusion/<network>/`.
    pub network: String,
    pub scenario: Arc<Scenario>,
    /// Index of the scheme in the scenario (see [`scheme_index`](crate::scheme_index)).
    pub scheme: usize,
    pub seed: u64,
    pub mode: Mode,
    /// Each node stops after this many iterations (`None`: when stopped).
    pub iterations: Option<u64>,
    pub keyframe_every: u64,
    /// Telemetry reports per second per node (version 0's rate; the control service, when
    /// there is one, starts with it too).
    pub telemetry_hz: f64,
    pub round_timeout: Duration,
    /// How long a node waits for its neighbours, and the harness for every node, at start.
    pub startup_timeout: Duration,
    pub stale_after: Duration,
    pub links: LinkPlan,
    /// `(seq, msd)` telemetry samples kept per node (the oldest go first).
    pub history: usize,
    /// Bound on closing one session, and on a cancelled node's stopping.
    pub close_timeout: Duration,
    /// The faults every node consults, so that a run can be faulty from its first update
    /// (also reachable as [`Harness::faults`](crate::Harness::faults)).
    pub faults: Arc<Faults>,
    /// Run the control service with these options (`None`: no control service).
    pub control: Option<ApiOptions>,
    /// Transport security: the directory `diffusion certs` (or
    /// [`diffusion_security::generate`]) filled. Then the links are not a peer mesh but what a
    /// secured deployment runs: one in-process zenoh router (TLS only, mutual TLS, the ACL of
    /// the network), and every node, the observer (identity `observer`) and the control
    /// service (identity `control`, on its own session) its clients, each with its identity's
    /// certificate. `links` is ignored then.
    pub security: Option<std::path::PathBuf>,
    /// Secured: how many routers (at least 1). Beyond one they are a mesh of named routers,
    /// `router-a`, `router-b`, ... ([`crate::router_names`]; the certificates must hold their
    /// identities), every client lists all of them, and node `k` starts from the
    /// `k mod R`-th.
    pub routers: usize,
    /// Red-team runs: the nodes the scenario's `[attack]` names run it (off by default).
    pub red_team: bool,
}

impl HarnessConfig {
    /// Free-running at 1000 Hz (unlimited), keyframes every 100 updates, telemetry at
    /// [`HARNESS_TELEMETRY_HZ`] (each report with the MSD of every iteration since the one
    /// before), a clique, the MSD of 8192 iterations kept per node.
    pub fn new(
        network: impl Into<String>,
        scenario: Arc<Scenario>,
        scheme: usize,
        seed: u64,
    ) -> Self {
        Self {
            network: network.into(),
            scenario,
            scheme,
            seed,
            mode: Mode::FreeRunning {
                rate_hz: Some(1000.0),
            },
            iterations: None,
            keyframe_every: 100,
            telemetry_hz: HARNESS_TELEMETRY_HZ,
            round_timeout: Duration::from_secs(2),
            startup_timeout: Duration::from_secs(20),
            stale_after: Duration::from_secs(2),
            links: LinkPlan::Clique,
            history: 8192,
            close_timeout: Duration::from_secs(5),
            faults: Arc::new(Faults::default()),
            control: None,
            security: None,
            routers: 1,
            red_team: false,
        }
    }
}
