//! A harness's life: [`Harness::start`] (the observer, one session per node, every node
//! launched, returning once the observer sees them all), the links of each node, kill and
//! restart of one node on its old endpoint, and [`Harness::stop`]; the accessors.

use std::sync::{Arc, Mutex};

use diffusion_node::{Keys, NodeReport, NodeSpec, run_node};
use diffusion_proto::pb;
use prost::Message;
use tokio_util::sync::CancellationToken;
use zenoh::Session;
use zenoh::sample::SampleKind;

use crate::control::open_control;
use crate::observer::{Observed, View, lock};
use crate::replicas::NodeHooks;
use crate::routers::Routers;
use crate::sessions::{close, open_fresh, open_secured, reopen};
use crate::{
    Faults, Harness, HarnessConfig, HarnessError, Identity, Inspector, LinkPlan, Running, Slot,
    zenoh_err,
};

impl Harness {
    /// Opens the observer and one session per node, starts every node, and returns once the
    /// observer sees every node's liveliness token (within `startup_timeout`).
    pub async fn start(config: HarnessConfig) -> Result<Self, HarnessError> {
        let n = config.scenario.nodes();
        let schemes = config.scenario.schemes.len();
        if config.scheme >= schemes {
            return Err(HarnessError::NoSuchScheme {
                index: config.scheme,
                schemes,
            });
        }
        let keys = Keys::new(&config.network);
        let (routers, observer, observer_endpoint) = match &config.security {
            None => {
                let (observer, endpoint) = open_fresh(&[]).await?;
                (None, observer, endpoint)
            }
            Some(dir) => {
                let routers = Routers::open(dir, &config.network, n, config.routers.max(1)).await?;
                let observer = open_secured(
                    dir,
                    &Identity::Observer,
                    routers.deployment(),
                    &routers.connect_for(0),
                )
                .await?;
                let endpoint = routers.endpoints()[0].clone();
                (Some(routers), observer, endpoint)
            }
        };
        let control_session = match (&config.security, &config.control, &routers) {
            (Some(dir), Some(_), Some(routers)) => Some(
                open_secured(
                    dir,
                    &Identity::Control,
                    routers.deployment(),
                    &routers.connect_for(1),
                )
                .await?,
            ),
            _ => None,
        };
        let observed = Arc::new(Mutex::new(Observed {
            views: vec![View::default(); n],
            capacity: config.history.max(1),
        }));
        let telemetry = {
            let observed = observed.clone();
            observer
                .declare_subscriber(keys.all_telemetry())
                .callback(move |sample| {
                    if let Ok(t) = pb::Telemetry::decode(&*sample.payload().to_bytes()) {
                        lock(&observed).telemetry(t);
                    }
                })
                .await
                .map_err(zenoh_err)?
        };
        let alive = {
            let (observed, keys) = (observed.clone(), keys.clone());
            observer
                .liveliness()
                .declare_subscriber(keys.all_alive())
                .history(true)
                .callback(move |sample| {
                    let Some(k) = keys.alive_id(sample.key_expr().as_str()) else {
                        return;
                    };
                    let mut o = lock(&observed);
                    if let Some(view) = k.checked_sub(1).and_then(|i| o.views.get_mut(i)) {
                        view.alive = sample.kind() == SampleKind::Put;
                    }
                })
                .await
                .map_err(zenoh_err)?
        };
        let control = match &config.control {
            Some(options) => Some(
                open_control(
                    control_session.as_ref().unwrap_or(&observer),
                    &config,
                    options.clone(),
                )
                .await?,
            ),
            None => None,
        };
        let mut harness = Self {
            control,
            root: CancellationToken::new(),
            observer: Some(observer),
            observer_endpoint,
            routers,
            control_session,
            observed,
            _subscribers: vec![telemetry, alive],
            slots: Vec::with_capacity(n),
            keys,
            config,
        };
        // Every session first, then every node, so that they start close together.
        let mut sessions = Vec::with_capacity(n);
        for k in 0..n {
            let (session, endpoint) = match &harness.config.security {
                None if harness.shared() => {
                    (harness.shared_session()?, harness.observer_endpoint.clone())
                }
                None => open_fresh(&harness.connect_list(k, |j| j < k)).await?,
                Some(dir) => {
                    let endpoint = harness.observer_endpoint.clone();
                    let who = Identity::Node(k + 1);
                    let s = harness.open_client(dir, &who, k).await?;
                    (s, endpoint)
                }
            };
            harness.slots.push(Slot {
                endpoint,
                inspector: Arc::new(Inspector::default()),
                running: None,
            });
            sessions.push(session);
        }
        for (k, session) in sessions.into_iter().enumerate() {
            harness.launch(k, session);
        }
        let waited = harness.config.startup_timeout;
        if harness
            .wait_until(|h| h.alive().iter().all(|&a| a), waited)
            .await
            .is_err()
        {
            let missing = (0..n).filter(|&k| !harness.alive()[k]).collect();
            // best effort: the startup error is what matters
            let _ = harness.shutdown().await;
            return Err(HarnessError::Startup { missing, waited });
        }
        Ok(harness)
    }

    /// The observer's endpoint and those of the nodes `k` is linked with and `pick` selects.
    fn connect_list(&self, k: usize, pick: impl Fn(usize) -> bool) -> Vec<String> {
        let linked: Vec<usize> = match self.config.links {
            LinkPlan::Clique => (0..self.config.scenario.nodes())
                .filter(|&j| j != k)
                .collect(),
            LinkPlan::Neighbours => self.config.scenario.topology.neighbours(k).to_vec(),
            LinkPlan::Shared => Vec::new(),
        };
        std::iter::once(self.observer_endpoint.clone())
            .chain(
                linked
                    .into_iter()
                    .filter(|&j| pick(j))
                    .filter_map(|j| self.slots.get(j).map(|s| s.endpoint.clone())),
            )
            .collect()
    }

    /// Whether the nodes run on the observer's session ([`LinkPlan::Shared`], unsecured).
    fn shared(&self) -> bool {
        self.config.links == LinkPlan::Shared && self.config.security.is_none()
    }

    /// The observer's session, for a node of a shared harness.
    fn shared_session(&self) -> Result<Session, HarnessError> {
        self.observer
            .clone()
            .ok_or_else(|| HarnessError::Zenoh("the harness is stopped".into()))
    }

    fn spec(&self, k: usize) -> NodeSpec {
        let c = &self.config;
        let mut spec = NodeSpec::new(c.network.clone(), c.scenario.clone(), c.scheme, k, c.seed);
        spec.iterations = c.iterations;
        spec.mode = c.mode;
        spec.red_team = c.red_team;
        spec.keyframe_every = c.keyframe_every;
        spec.telemetry_hz = c.telemetry_hz;
        spec.round_timeout = c.round_timeout;
        spec.startup_timeout = c.startup_timeout;
        spec.stale_after = c.stale_after;
        spec.hooks = Some(Arc::new(NodeHooks {
            faults: c.faults.clone(),
            inspector: self.slots[k].inspector.clone(),
        }));
        spec
    }

    fn launch(&mut self, k: usize, session: Session) {
        let spec = self.spec(k);
        let token = self.root.child_token();
        let task = {
            let (session, token) = (session.clone(), token.clone());
            tokio::spawn(async move { run_node(&session, spec, token).await })
        };
        self.slots[k].running = Some(Running {
            session,
            token,
            task,
        });
    }

    pub(crate) fn check_index(&self, k: usize) -> Result<(), HarnessError> {
        if k < self.slots.len() {
            Ok(())
        } else {
            Err(HarnessError::NoSuchNode {
                index: k,
                nodes: self.slots.len(),
            })
        }
    }

    /// The endpoint the nodes connect to: the observer's (a peer mesh), or the router's
    /// `tls/` endpoint (secured).
    pub fn endpoint(&self) -> &str {
        &self.observer_endpoint
    }

    /// Secured: a new client session of `who` to the router, with that identity's certificate
    /// (an impostor holding node 3's certificate, an observer tool, ...).
    pub async fn open_as(&self, who: &Identity) -> Result<Session, HarnessError> {
        let dir = self
            .config
            .security
            .as_ref()
            .ok_or_else(|| HarnessError::Zenoh("the harness is not secured".into()))?;
        self.open_client(dir, who, 0).await
    }

    /// Secured: a client session of `who` to the routers, from the `first mod R`-th.
    async fn open_client(
        &self,
        dir: &std::path::Path,
        who: &Identity,
        first: usize,
    ) -> Result<Session, HarnessError> {
        let routers = self
            .routers
            .as_ref()
            .ok_or_else(|| HarnessError::Zenoh("the harness has no router".into()))?;
        open_secured(dir, who, routers.deployment(), &routers.connect_for(first)).await
    }

    fn routers_mut(&mut self) -> Result<&mut Routers, HarnessError> {
        self.routers
            .as_mut()
            .ok_or_else(|| HarnessError::Zenoh("the harness has no router (not secured)".into()))
    }

    /// Secured: every router's `tls/` endpoint, in order.
    pub fn router_endpoints(&self) -> Vec<String> {
        self.routers
            .as_ref()
            .map(Routers::endpoints)
            .unwrap_or_default()
    }

    /// Secured: how many routers run the network (running or not).
    pub fn routers(&self) -> usize {
        self.routers.as_ref().map_or(0, Routers::len)
    }

    /// Secured: whether router `i` runs.
    pub fn router_running(&self, i: usize) -> bool {
        self.routers.as_ref().is_some_and(|r| r.is_running(i))
    }

    /// Secured: stops router `i` (its session closed): the clients linked to it lose their
    /// link and go to another router, if one runs.
    pub async fn kill_router(&mut self, i: usize) -> Result<(), HarnessError> {
        let timeout = self.config.close_timeout;
        self.routers_mut()?.kill(i, timeout).await
    }

    /// Secured: starts router `i` again on its endpoint, linked to the others.
    pub async fn restart_router(&mut self, i: usize) -> Result<(), HarnessError> {
        self.routers_mut()?.restart(i).await
    }

    /// Secured: the index of the router node `k`'s session is linked to now (`None`: no
    /// router link, or not running).
    pub async fn router_of(&self, k: usize) -> Option<usize> {
        let session = &self.slots.get(k)?.running.as_ref()?.session;
        let linked: Vec<String> = session
            .info()
            .routers_zid()
            .await
            .map(|z| z.to_string())
            .collect();
        let routers = self.routers.as_ref()?;
        (0..routers.len()).find(|&i| routers.zid(i).is_some_and(|z| linked.contains(&z)))
    }

    /// Secured: whether the observer has a router link now.
    pub async fn observer_linked(&self) -> bool {
        match &self.observer {
            Some(s) => s.info().routers_zid().await.next().is_some(),
            None => false,
        }
    }

    /// Number of nodes.
    pub fn nodes(&self) -> usize {
        self.slots.len()
    }

    /// The configuration it runs.
    pub fn config(&self) -> &HarnessConfig {
        &self.config
    }

    /// The key expressions of the network.
    pub fn keys(&self) -> &Keys {
        &self.keys
    }

    /// The faults every node consults (0-based node ids).
    pub fn faults(&self) -> &Faults {
        &self.config.faults
    }

    /// The observer's session (any zenoh client of the network could do what it does).
    pub fn observer(&self) -> Option<&Session> {
        self.observer.as_ref()
    }

    /// Whether node `k` was started and not killed (it may have finished its iterations).
    pub fn is_running(&self, k: usize) -> bool {
        self.slots.get(k).is_some_and(|s| s.running.is_some())
    }

    /// Whether node `k`'s task has ended (its iterations done, or it failed).
    pub fn is_finished(&self, k: usize) -> bool {
        self.slots
            .get(k)
            .and_then(|s| s.running.as_ref())
            .is_some_and(|r| r.task.is_finished())
    }

    /// Stops node `k`: cancels it, waits for its report (bounded), closes its session
    /// (bounded). Its neighbours see its liveliness token go.
    pub async fn kill(&mut self, k: usize) -> Result<NodeReport, HarnessError> {
        self.check_index(k)?;
        let running = self.slots[k]
            .running
            .take()
            .ok_or(HarnessError::WrongState {
                index: k,
                state: "not running",
            })?;
        let result = self.end(k, running).await;
        lock(&self.observed).views[k].latest = None;
        result
    }

    /// Cancels a node, collects its report and closes its session.
    async fn end(&self, k: usize, running: Running) -> Result<NodeReport, HarnessError> {
        let Running {
            session,
            token,
            mut task,
        } = running;
        token.cancel();
        let waited = self.config.close_timeout;
        let result = match tokio::time::timeout(waited, &mut task).await {
            Ok(Ok(Ok(report))) => Ok(report),
            Ok(Ok(Err(source))) => Err(HarnessError::Node { index: k, source }),
            Ok(Err(e)) => Err(HarnessError::Task {
                index: k,
                reason: e.to_string(),
            }),
            Err(_) => {
                task.abort();
                Err(HarnessError::StopTimeout { index: k, waited })
            }
        };
        // a shared session is the observer's: the node's declarations went with its task
        if !self.shared() {
            close(session, waited).await;
        }
        result
    }

    /// Starts node `k` again, from scratch (iteration 1, zero estimate), on a new session
    /// listening on its old endpoint and linked again with the nodes of its plan.
    pub async fn restart(&mut self, k: usize) -> Result<(), HarnessError> {
        self.check_index(k)?;
        if self.slots[k].running.is_some() {
            return Err(HarnessError::WrongState {
                index: k,
                state: "running",
            });
        }
        let session = match &self.config.security {
            None if self.shared() => self.shared_session()?,
            None => {
                let connect = self.connect_list(k, |_| true);
                reopen(&self.slots[k].endpoint, &connect).await?
            }
            Some(dir) => {
                let who = Identity::Node(k + 1);
                self.open_client(&dir.clone(), &who, k).await?
            }
        };
        {
            let mut o = lock(&self.observed);
            let view = &mut o.views[k];
            view.latest = None;
            view.history.clear();
        }
        self.launch(k, session);
        Ok(())
    }

    /// Stops every node and closes every session; the reports of the nodes that were running
    /// (not killed), by index. The first node failure, if any, is the error.
    pub async fn stop(mut self) -> Result<Vec<NodeReport>, HarnessError> {
        self.shutdown().await
    }

    async fn shutdown(&mut self) -> Result<Vec<NodeReport>, HarnessError> {
        self.root.cancel();
        let mut reports = Vec::new();
        let mut first_error = None;
        for k in 0..self.slots.len() {
            if let Some(running) = self.slots[k].running.take() {
                match self.end(k, running).await {
                    Ok(r) => reports.push(r),
                    Err(e) => {
                        first_error.get_or_insert(e);
                    }
                }
            }
        }
        self._subscribers.clear();
        // the control's declarations live on the observer's session (or, secured, its own)
        self.control = None;
        for session in [self.control_session.take(), self.observer.take()]
            .into_iter()
            .flatten()
        {
            close(session, self.config.close_timeout).await;
        }
        if let Some(routers) = &mut self.routers {
            routers.close_all(self.config.close_timeout).await;
        }
        match first_error {
            Some(e) => Err(e),
            None => Ok(reports),
        }
    }
}
