//! The network file: what every node of one deployment shares (TOML, `deny_unknown_fields`),
//! read by `diffusion node --config FILE --id K`. A commented example is
//! `config/network.toml`; a test parses it.
//!
//! Zenoh keeps its own conventions: `[zenoh] config_file` (or the `ZENOH_CONFIG` environment
//! variable) names a zenoh JSON5 configuration that is used as it is, and the few keys of
//! `[zenoh]` here (mode, endpoints, multicast scouting) override it only when they are set.
//! Without a zenoh file a node is a peer with multicast scouting off: endpoints are explicit.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use diffusion_estimator::limits::InputLimits;
use diffusion_estimator::resilience::{Resilience, ResilienceBody};
use diffusion_estimator::{ConfigError, Scenario};
use serde::Deserialize;
use thiserror::Error;

use crate::{Mode, NodeSpec, SourceSpec};

/// Why a network file was refused.
#[derive(Debug, Error)]
pub enum ConfigFileError {
    #[error("cannot read network file {path}: {reason}")]
    Io { path: String, reason: String },
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
    #[error(transparent)]
    Scenario(#[from] ConfigError),
    #[error("{0}")]
    Invalid(String),
    #[error("zenoh configuration: {0}")]
    Zenoh(String),
    #[error("security: {0}")]
    Security(String),
}

fn default_network() -> String {
    "paper".into()
}
fn default_scenario() -> String {
    "paper-fig3".into()
}

/// The network file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkFile {
    /// Key-expression prefix `diffusion/<network>/`.
    #[serde(default = "default_network")]
    pub network: String,
    /// A built-in scenario or a scenario TOML file (relative to the network file).
    #[serde(default = "default_scenario")]
    pub scenario: String,
    /// The scheme label within the scenario (default: its first cooperating scheme).
    pub scheme: Option<String>,
    /// Default: the scenario's seed.
    pub seed: Option<u64>,
    /// Stop after this many iterations; absent: run until stopped.
    pub iterations: Option<u64>,
    #[serde(default)]
    pub node: NodeSection,
    #[serde(default)]
    pub source: SourceSection,
    #[serde(default)]
    pub zenoh: ZenohSection,
    /// The deployment's zenoh routers by name: `[routers] a = "tls/router-a:7447"`. Each runs
    /// as `diffusion router --name a` (identity `router-a`), links to the others, and enforces
    /// the ACL on its own clients. Every client whose `[zenoh] connect` is empty connects to
    /// all of them: to one, and to another when it loses that one (node `k` tries them from
    /// the `(k-1) mod R`-th, so the nodes are spread over the routers).
    #[serde(default)]
    pub routers: std::collections::BTreeMap<String, String>,
    /// The resilient combination of the deployment: `resilience = {exclude = F, window = W}`,
    /// or `resilience = "off"`. Absent: [`DEPLOYMENT_RESILIENCE`] wherever every node has
    /// more neighbours than it leaves out, and off (with a one-line notice) where one has
    /// not. Applied to every cooperating scheme of the scenario that sets none itself
    /// ([`deployment_scenario`](Self::deployment_scenario)); a bare scenario (`diffusion
    /// simulate`, `diffusion run`) keeps its own schemes.
    #[serde(default)]
    pub resilience: Option<ResilienceSetting>,
    /// What a node accepts from the network (`max_abs_value`, `max_seq_jump`,
    /// `max_version_jump`; the defaults of [`InputLimits`]).
    #[serde(default)]
    pub limits: InputLimits,
    /// Transport security: `[security] certs = DIR` (what `diffusion certs` writes) makes every
    /// service a mutual-TLS client of the router, which enforces the ACL
    /// ([`zenoh_config_as`](Self::zenoh_config_as)).
    #[serde(default)]
    pub security: SecuritySection,
    /// The control service's `[control]` table, read by `diffusion control` (see
    /// [`section`](Self::section)); nodes ignore it.
    #[serde(default)]
    pub control: Option<toml::Table>,
    /// Directory relative paths are resolved against.
    #[serde(skip)]
    base: PathBuf,
    /// The file's name, for errors.
    #[serde(skip)]
    origin: String,
}

/// A deployment's resilience unless its network file says otherwise: each node leaves its
/// worst neighbour out, scored over its last 100 samples. A neighbour holding a valid
/// certificate that lies then costs the honest nodes 0.7 dB instead of 19 dB (the compose
/// test's red-team step), at almost no cost without an attack (the margin of
/// [`Resilience::margin`](diffusion_estimator::resilience::Resilience::margin)).
pub const DEPLOYMENT_RESILIENCE: Resilience = Resilience {
    exclude: 1,
    window: diffusion_estimator::resilience::DEFAULT_WINDOW,
};

/// `endpoints` rotated to start from the `first mod len`-th: the order a client with share
/// `first` tries the routers in, so that the clients spread over them.
pub fn starting_from(endpoints: &[String], first: usize) -> Vec<String> {
    if endpoints.is_empty() {
        return Vec::new();
    }
    let first = first % endpoints.len();
    endpoints[first..]
        .iter()
        .chain(&endpoints[..first])
        .cloned()
        .collect()
}

/// The network file's `resilience` key: `"off"` or `{exclude = F, window = W}`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum ResilienceSetting {
    Word(String),
    Set(ResilienceBody),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ModeName {
    Lockstep,
    #[default]
    FreeRunning,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NodeSection {
    pub mode: ModeName,
    /// Free-running pace of the synthetic and CSV sources; 0: as fast as possible.
    pub rate_hz: f64,
    pub keyframe_every: u64,
    /// Telemetry reports per second (version 0's rate; the control service may change it).
    pub telemetry_hz: f64,
    pub round_timeout_ms: u64,
    pub startup_timeout_ms: u64,
    pub stale_after_ms: u64,
}

impl Default for NodeSection {
    fn default() -> Self {
        Self {
            mode: ModeName::FreeRunning,
            rate_hz: 1000.0,
            keyframe_every: 100,
            telemetry_hz: diffusion_proto::telemetry::DEFAULT_TELEMETRY_HZ,
            round_timeout_ms: 2000,
            startup_timeout_ms: 10_000,
            stale_after_ms: 2000,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum SourceKind {
    #[default]
    Synthetic,
    Samples,
    Csv,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SourceSection {
    pub kind: SourceKind,
    /// CSV file; `{k}` is the node id.
    pub path: Option<PathBuf>,
    /// `w_o` of external data, when known (for the MSD in telemetry).
    pub target: Option<Vec<f64>>,
    /// The nodes (1-based) that take this source; the others run the synthetic one. Absent:
    /// every node. So one network file serves a deployment where only some nodes have a
    /// sensor (`kind = "samples"`, `nodes = [2]`: node 2 takes `diffusion feed`'s samples).
    pub nodes: Option<Vec<usize>>,
}

/// `[security]`: where the deployment's certificates are.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SecuritySection {
    /// The directory `diffusion certs` filled (one subdirectory per identity), or the one
    /// identity's own directory (`ca.pem`, `cert.pem`, `key.pem`) a container mounted; relative
    /// to the network file. Absent: plaintext (loopback only is advised).
    pub certs: Option<PathBuf>,
}

/// How a node's zenoh session is configured.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohSection {
    /// A zenoh JSON5 configuration file, used as it is (`ZENOH_CONFIG` does the same).
    pub config_file: Option<PathBuf>,
    /// `peer`, `client` or `router`.
    pub mode: Option<String>,
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    pub multicast_scouting: Option<bool>,
}

impl NetworkFile {
    pub fn load(path: &Path) -> Result<Self, ConfigFileError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigFileError::Io {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
        Self::from_toml(&text, &path.display().to_string(), &base)
    }

    /// Parses `text`; `origin` names it in errors; relative paths are taken from `base`.
    pub fn from_toml(text: &str, origin: &str, base: &Path) -> Result<Self, ConfigFileError> {
        let mut file: Self = toml::from_str(text).map_err(|e| ConfigFileError::Parse {
            path: origin.to_string(),
            message: e.message().to_string(),
        })?;
        file.base = base.to_path_buf();
        file.origin = origin.to_string();
        file.check()?;
        Ok(file)
    }

    /// `p` relative to the network file's directory (absolute paths as they are).
    pub fn resolve_path(&self, p: &Path) -> PathBuf {
        self.resolve(p)
    }

    fn resolve(&self, p: &Path) -> PathBuf {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.base.join(p)
        }
    }

    fn check(&self) -> Result<(), ConfigFileError> {
        let bad = |m: String| Err(ConfigFileError::Invalid(m));
        let n = &self.node;
        if !(n.rate_hz.is_finite() && n.rate_hz >= 0.0) {
            return bad(format!("node.rate_hz must be ≥ 0, got {}", n.rate_hz));
        }
        if n.round_timeout_ms == 0 {
            return bad("node.round_timeout_ms must be > 0".into());
        }
        self.limits.check()?;
        if self.source.kind == SourceKind::Csv && self.source.path.is_none() {
            return bad("source.kind = \"csv\" needs source.path".into());
        }
        if let Some(nodes) = &self.source.nodes {
            if nodes.is_empty() {
                return bad(
                    "source.nodes = [] names no node: remove the key for every node".into(),
                );
            }
            if let Some(k) = nodes.iter().find(|&&k| k == 0) {
                return bad(format!("source.nodes: node ids are 1-based, got {k}"));
            }
        }
        if self.network.is_empty() || self.network.contains(['/', '*', '$', '?', '#']) {
            return bad(format!(
                "network `{}` must be a non-empty key-expression chunk (no / * $ ? #)",
                self.network
            ));
        }
        for (name, endpoint) in &self.routers {
            diffusion_security::RouterName::new(name).map_err(|_| {
                ConfigFileError::Invalid(format!(
                    "[routers] `{name}`: a router's name is 1 to {} lower-case letters, digits and inner `-` (it becomes router-{name})",
                    diffusion_security::RouterName::MAX_LEN
                ))
            })?;
            let proto_ok = endpoint.starts_with("tls/") || endpoint.starts_with("tcp/");
            if !proto_ok || !endpoint.contains(':') {
                return bad(format!(
                    "[routers] {name} = \"{endpoint}\": expected an endpoint such as \"tls/router-{name}:7447\""
                ));
            }
        }
        if let Some(mode) = &self.zenoh.mode
            && !["peer", "client", "router"].contains(&mode.as_str())
        {
            return bad(format!(
                "zenoh.mode must be peer, client or router, got `{mode}`"
            ));
        }
        Ok(())
    }

    /// The `[control]` table as `T` (its default when the table is absent); errors name the
    /// file and the table.
    pub fn control_section<T: serde::de::DeserializeOwned + Default>(
        &self,
    ) -> Result<T, ConfigFileError> {
        match &self.control {
            None => Ok(T::default()),
            Some(table) => {
                toml::Value::Table(table.clone())
                    .try_into()
                    .map_err(|e: toml::de::Error| ConfigFileError::Parse {
                        path: self.origin.clone(),
                        message: format!("[control]: {}", e.message()),
                    })
            }
        }
    }

    /// The scenario the file names, as the deployment runs it (with its resilience:
    /// [`deployment_scenario`](Self::deployment_scenario)).
    pub fn scenario(&self) -> Result<Scenario, ConfigFileError> {
        self.deployment_scenario().map(|(scenario, _)| scenario)
    }

    /// The scenario the file names with the deployment's resilience applied to every
    /// cooperating scheme that sets none of its own, and, when the default
    /// ([`DEPLOYMENT_RESILIENCE`]) does not fit the topology, the one line that says it runs
    /// without (for `diffusion node` and `diffusion control` to print). A setting the file
    /// gives explicitly that does not fit is an error.
    pub fn deployment_scenario(&self) -> Result<(Scenario, Option<String>), ConfigFileError> {
        let name = match self.scenario.as_str() {
            builtin if diffusion_estimator::scenario::BUILT_IN.contains(&builtin) => {
                builtin.to_string()
            }
            path => self.resolve(Path::new(path)).display().to_string(),
        };
        let mut scenario = Scenario::load(&name)?;
        let t = &scenario.topology;
        let degrees: Vec<(usize, usize)> =
            (0..t.len()).map(|k| (k, t.neighbours(k).len())).collect();
        let resilience = match &self.resilience {
            Some(ResilienceSetting::Word(w)) if w == "off" => return Ok((scenario, None)),
            Some(ResilienceSetting::Word(w)) => {
                return Err(ConfigFileError::Invalid(format!(
                    "resilience = \"{w}\": give \"off\" or {{exclude = F, window = W}}"
                )));
            }
            Some(ResilienceSetting::Set(body)) => {
                let r = body.resilience();
                r.check(degrees.iter().copied())
                    .map_err(|e| ConfigFileError::Invalid(format!("network file: {e}")))?;
                r
            }
            None => match DEPLOYMENT_RESILIENCE.check(degrees.iter().copied()) {
                Ok(()) => DEPLOYMENT_RESILIENCE,
                Err(e) => {
                    let lonely: Vec<String> = degrees
                        .iter()
                        .filter(|(_, d)| *d <= DEPLOYMENT_RESILIENCE.exclude)
                        .map(|(k, _)| (k + 1).to_string())
                        .collect();
                    let notice = format!(
                        "resilience off: the default (leave the worst neighbour out) needs every node to have 2 neighbours or more, and node{} {} ha{} fewer ({e}); set `resilience` in the network file to silence this",
                        if lonely.len() == 1 { "" } else { "s" },
                        lonely.join(", "),
                        if lonely.len() == 1 { "s" } else { "ve" },
                    );
                    return Ok((scenario, Some(notice)));
                }
            },
        };
        for spec in &mut scenario.schemes {
            if spec.kind.cooperates() && !spec.resilience.is_on() {
                spec.resilience = resilience;
            }
        }
        Ok((scenario, None))
    }

    /// The index of the configured scheme in `scenario`.
    pub fn scheme_index(&self, scenario: &Scenario) -> Result<usize, ConfigFileError> {
        match &self.scheme {
            Some(label) => scenario
                .schemes
                .iter()
                .position(|s| &s.label == label)
                .ok_or_else(|| {
                    ConfigFileError::Invalid(format!(
                        "scheme `{label}` is not in scenario `{}` (it has: {})",
                        scenario.name,
                        scenario.labels().join(", ")
                    ))
                }),
            None => scenario
                .schemes
                .iter()
                .position(|s| s.kind.cooperates())
                .ok_or_else(|| {
                    ConfigFileError::Invalid(format!(
                        "scenario `{}` has no cooperating scheme",
                        scenario.name
                    ))
                }),
        }
    }

    /// The nodes (1-based) of a network of `nodes` that take the file's `[source]`: its
    /// `nodes`, or all of them. An id beyond `nodes` is an error.
    pub fn source_nodes(&self, nodes: usize) -> Result<Vec<usize>, ConfigFileError> {
        match &self.source.nodes {
            None => Ok((1..=nodes).collect()),
            Some(list) => {
                if let Some(k) = list.iter().find(|&&k| k == 0 || k > nodes) {
                    return Err(ConfigFileError::Invalid(format!(
                        "source.nodes: node {k} is not in the network (ids are 1..={nodes})"
                    )));
                }
                let mut list = list.clone();
                list.sort_unstable();
                list.dedup();
                Ok(list)
            }
        }
    }

    /// The nodes (1-based) that take samples from a sensor (`[source] kind = "samples"`): the
    /// ones whose `sensor-<k>` identity the deployment needs.
    pub fn sensor_nodes(&self, nodes: usize) -> Result<Vec<usize>, ConfigFileError> {
        match self.source.kind {
            SourceKind::Samples => self.source_nodes(nodes),
            SourceKind::Synthetic | SourceKind::Csv => Ok(Vec::new()),
        }
    }

    /// The spec of node `id` (1-based).
    pub fn node_spec(
        &self,
        scenario: Arc<Scenario>,
        id: usize,
    ) -> Result<NodeSpec, ConfigFileError> {
        let nodes = scenario.nodes();
        if id == 0 || id > nodes {
            return Err(ConfigFileError::Invalid(format!(
                "node id {id} is not in the network (ids are 1..={nodes})"
            )));
        }
        let scheme = self.scheme_index(&scenario)?;
        let m = scenario.dimension();
        if let Some(target) = &self.source.target
            && target.len() != m
        {
            return Err(ConfigFileError::Invalid(format!(
                "source.target has {} values, the scenario has m = {m}",
                target.len()
            )));
        }
        let seed = self.seed.unwrap_or(scenario.seed);
        let mut spec = NodeSpec::new(self.network.clone(), scenario, scheme, id - 1, seed);
        let n = &self.node;
        spec.iterations = self.iterations;
        spec.mode = match n.mode {
            ModeName::Lockstep => Mode::Lockstep,
            ModeName::FreeRunning => Mode::FreeRunning {
                rate_hz: (n.rate_hz > 0.0).then_some(n.rate_hz),
            },
        };
        let takes_source = self.source_nodes(nodes)?.contains(&id);
        spec.source = match self.source.kind {
            _ if !takes_source => SourceSpec::Synthetic,
            SourceKind::Synthetic => SourceSpec::Synthetic,
            SourceKind::Samples => SourceSpec::Samples,
            SourceKind::Csv => {
                SourceSpec::Csv(self.resolve(self.source.path.as_deref().unwrap_or(Path::new(""))))
            }
        };
        // the synthetic source knows its w_o; the target is external data's
        spec.target = self.source.target.clone().filter(|_| takes_source);
        spec.keyframe_every = n.keyframe_every;
        spec.telemetry_hz = diffusion_proto::telemetry::check_telemetry_hz(n.telemetry_hz)
            .map_err(|e| ConfigFileError::Invalid(format!("node.telemetry_hz: {e}")))?;
        spec.round_timeout = Duration::from_millis(n.round_timeout_ms);
        spec.startup_timeout = Duration::from_millis(n.startup_timeout_ms);
        spec.stale_after = Duration::from_millis(n.stale_after_ms.max(1));
        spec.limits = self.limits;
        Ok(spec)
    }

    /// The zenoh configuration of a node, see [`ZenohSection::zenoh_config`] (without the
    /// `[security]` section; [`zenoh_config_as`](Self::zenoh_config_as) adds it).
    pub fn zenoh_config(&self) -> Result<zenoh::Config, ConfigFileError> {
        let mut section = self.zenoh.clone();
        section.config_file = section.config_file.map(|p| self.resolve(&p));
        section.zenoh_config()
    }

    /// The named routers of `[routers]` (checked when the file was read).
    pub fn router_names(&self) -> Vec<diffusion_security::RouterName> {
        self.routers
            .keys()
            .filter_map(|n| diffusion_security::RouterName::new(n).ok())
            .collect()
    }

    /// What `who` connects to: the file's `[zenoh] connect` when it names endpoints; else, for
    /// a client, every router of `[routers]`, starting with its own share (node `k` from the
    /// `(k-1) mod R`-th); for router `router-<name>`, the other routers.
    pub fn connect_for(&self, who: &diffusion_security::Identity) -> Vec<String> {
        use diffusion_security::Identity;
        if let Identity::Router(name) = who {
            return self
                .routers
                .iter()
                .filter(|(n, _)| n.as_str() != name.as_str())
                .map(|(_, e)| e.clone())
                .collect();
        }
        if !self.zenoh.connect.is_empty() || self.routers.is_empty() {
            return self.zenoh.connect.clone();
        }
        let endpoints: Vec<String> = self.routers.values().cloned().collect();
        let first = match who {
            Identity::Node(k) => k.saturating_sub(1),
            _ => 0,
        };
        starting_from(&endpoints, first)
    }

    /// Whether `[security]` is set.
    pub fn secured(&self) -> bool {
        self.security.certs.is_some()
    }

    /// The certificate directory of `[security]`, resolved against the file's directory.
    pub fn certs_dir(&self) -> Option<PathBuf> {
        self.security.certs.as_deref().map(|p| self.resolve(p))
    }

    /// With `[security]`: when `who`'s certificate expires (what its telemetry, `/metrics`
    /// and its 30-day warning tell).
    pub fn certificate_expiry(
        &self,
        who: &diffusion_security::Identity,
    ) -> Option<std::time::SystemTime> {
        crate::security::certificate_expiry(&self.certs_dir()?, who)
    }

    /// The zenoh configuration of the service `who` runs as: [`zenoh_config`](Self::zenoh_config)
    /// and, with `[security]`, its identity's mutual TLS ([`crate::security::secure`]): the
    /// certificate is checked first (one clear line when it is missing, expired, for another
    /// identity or from another CA), every endpoint must be `tls/`, and every service but the
    /// router is a client (the router's ACL is enforced per link: peers linked to each other
    /// would bypass it).
    pub fn zenoh_config_as(
        &self,
        who: &diffusion_security::Identity,
    ) -> Result<zenoh::Config, ConfigFileError> {
        let mut file = self.clone();
        if !who.is_router() {
            file.zenoh.connect = self.connect_for(who);
        }
        let mut config = file.zenoh_config()?;
        if let Some(dir) = self.certs_dir() {
            let nodes = self.scenario()?.nodes();
            let routers = self.router_names();
            let deployment = crate::security::Deployment {
                network: &self.network,
                nodes,
                routers: &routers,
            };
            crate::security::secure(&mut config, &file.zenoh, &dir, who, deployment)?;
        }
        Ok(config)
    }
}

impl ZenohSection {
    /// Command-line endpoints replace the file's, when given (`--listen`, `--connect`).
    pub fn override_endpoints(&mut self, listen: &[String], connect: &[String]) {
        if !listen.is_empty() {
            self.listen = listen.to_vec();
        }
        if !connect.is_empty() {
            self.connect = connect.to_vec();
        }
    }

    /// The zenoh configuration: `config_file`, else `$ZENOH_CONFIG`, else a peer with
    /// multicast scouting off; then the keys set here on top.
    pub fn zenoh_config(&self) -> Result<zenoh::Config, ConfigFileError> {
        let zerr = |e: zenoh::Error| ConfigFileError::Zenoh(e.to_string());
        let file = self
            .config_file
            .clone()
            .or_else(|| std::env::var_os("ZENOH_CONFIG").map(PathBuf::from));
        let mut config = match &file {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| ConfigFileError::Zenoh(format!("{}: {e}", path.display())))?,
            None => {
                let mut c = zenoh::Config::default();
                c.insert_json5("mode", r#""peer""#).map_err(zerr)?;
                c.insert_json5("scouting/multicast/enabled", "false")
                    .map_err(zerr)?;
                c
            }
        };
        if let Some(mode) = &self.mode {
            config
                .insert_json5("mode", &format!("{mode:?}"))
                .map_err(zerr)?;
        }
        if let Some(on) = self.multicast_scouting {
            config
                .insert_json5("scouting/multicast/enabled", &on.to_string())
                .map_err(zerr)?;
        }
        let list = |v: &[String]| {
            serde_json::to_string(v).map_err(|e| ConfigFileError::Zenoh(e.to_string()))
        };
        if !self.listen.is_empty() {
            config
                .insert_json5("listen/endpoints", &list(&self.listen)?)
                .map_err(zerr)?;
        }
        if !self.connect.is_empty() {
            config
                .insert_json5("connect/endpoints", &list(&self.connect)?)
                .map_err(zerr)?;
        }
        Ok(config)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn repo() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
    }

    /// The commented example in the repository parses and gives a node spec.
    #[test]
    fn the_example_network_file_parses() {
        let path = repo().join("config/network.toml");
        let file = NetworkFile::load(&path).unwrap();
        let scenario = Arc::new(file.scenario().unwrap());
        let spec = file.node_spec(scenario.clone(), 3).unwrap();
        assert_eq!(spec.index, 2);
        assert_eq!(scenario.schemes[spec.scheme].label, "single-bit-sign");
        file.zenoh_config().unwrap();
    }

    #[test]
    fn a_deployment_runs_resilience_where_the_topology_allows_it() {
        let plain = |s: &Scenario| s.schemes.iter().all(|s| !s.resilience.is_on());
        // the paper network: every node has 2 neighbours or more
        let file = NetworkFile::from_toml("", "t", Path::new(".")).unwrap();
        let (scenario, notice) = file.deployment_scenario().unwrap();
        assert_eq!(notice, None);
        for s in &scenario.schemes {
            let expected = if s.kind.cooperates() {
                DEPLOYMENT_RESILIENCE
            } else {
                Resilience::default()
            };
            assert_eq!(s.resilience, expected, "{}", s.label);
        }
        // the paper's reproduction keeps its plain schemes
        assert!(plain(&Scenario::paper_fig3()));
        // said otherwise
        let file = NetworkFile::from_toml("resilience = \"off\"", "t", Path::new(".")).unwrap();
        assert!(plain(&file.scenario().unwrap()));
        let text = "resilience = {exclude = 1, window = 50}";
        let file = NetworkFile::from_toml(text, "t", Path::new(".")).unwrap();
        let scenario = file.scenario().unwrap();
        let full = scenario.schemes.iter().find(|s| s.label == "full").unwrap();
        assert_eq!(full.resilience.window, 50);
        for (text, needle) in [
            ("resilience = \"on\"", "give \"off\""),
            ("resilience = {exclude = 2}", "leaves node"),
            ("resilience = {exclude = 1, window = 5000}", "4096"),
        ] {
            let file = NetworkFile::from_toml(text, "t", Path::new(".")).unwrap();
            let message = file.scenario().unwrap_err().to_string();
            assert!(message.contains(needle), "{text}: {message}");
        }
        // node 1 with one neighbour: off, said in one line that names it
        let dir = std::env::temp_dir().join(format!("diffusion-lonely-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let paper = std::fs::read_to_string(repo().join("scenarios/paper.toml")).unwrap();
        assert!(paper.contains("[1, 3], "));
        std::fs::write(dir.join("lonely.toml"), paper.replace("[1, 3], ", "")).unwrap();
        let file = NetworkFile::from_toml("scenario = \"lonely.toml\"", "t", &dir).unwrap();
        let (scenario, notice) = file.deployment_scenario().unwrap();
        assert!(plain(&scenario));
        let notice = notice.expect("a notice");
        assert!(
            notice.contains("resilience off") && notice.contains("node 1 has fewer"),
            "{notice}"
        );
        assert!(!notice.contains('\n'));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_source_can_name_its_nodes_and_the_others_stay_synthetic() {
        let text = "[source]\nkind = \"samples\"\nnodes = [2, 5]\ntarget = [1, 2, 3, 4, 5, 6]";
        let file = NetworkFile::from_toml(text, "t", Path::new(".")).unwrap();
        let scenario = Arc::new(file.scenario().unwrap());
        assert_eq!(file.source_nodes(7).unwrap(), [2, 5]);
        assert_eq!(file.sensor_nodes(7).unwrap(), [2, 5]);
        for k in 1..=7 {
            let spec = file.node_spec(scenario.clone(), k).unwrap();
            let fed = k == 2 || k == 5;
            let expected = if fed {
                SourceSpec::Samples
            } else {
                SourceSpec::Synthetic
            };
            assert_eq!(spec.source, expected, "node {k}");
            assert_eq!(spec.target.is_some(), fed, "node {k}");
        }
        // without `nodes`: every node; a CSV source needs no sensor
        let all =
            NetworkFile::from_toml("[source]\nkind = \"samples\"", "t", Path::new(".")).unwrap();
        assert_eq!(all.sensor_nodes(3).unwrap(), [1, 2, 3]);
        let csv = "[source]\nkind = \"csv\"\npath = \"d-{k}.csv\"\nnodes = [1]";
        let csv = NetworkFile::from_toml(csv, "t", Path::new(".")).unwrap();
        assert_eq!(csv.sensor_nodes(7).unwrap(), Vec::<usize>::new());
        assert_eq!(
            csv.node_spec(scenario.clone(), 2).unwrap().source,
            SourceSpec::Synthetic
        );
        // ids outside the network
        for (text, needle) in [
            ("[source]\nnodes = []", "names no node"),
            ("[source]\nnodes = [0]", "1-based"),
        ] {
            let message = NetworkFile::from_toml(text, "t", Path::new("."))
                .unwrap_err()
                .to_string();
            assert!(message.contains(needle), "{text}: {message}");
        }
        let beyond = NetworkFile::from_toml("[source]\nnodes = [8]", "t", Path::new(".")).unwrap();
        let message = beyond.node_spec(scenario, 1).unwrap_err().to_string();
        assert!(
            message.contains("node 8 is not in the network"),
            "{message}"
        );
        assert!(beyond.source_nodes(7).is_err());
    }

    #[test]
    fn defaults_are_the_paper_network() {
        let file = NetworkFile::from_toml("", "empty", Path::new(".")).unwrap();
        let scenario = Arc::new(file.scenario().unwrap());
        let spec = file.node_spec(scenario.clone(), 1).unwrap();
        assert_eq!(spec.network, "paper");
        assert_eq!(scenario.schemes[spec.scheme].label, "full");
        assert_eq!(spec.seed, scenario.seed);
        assert_eq!(
            spec.mode,
            Mode::FreeRunning {
                rate_hz: Some(1000.0)
            }
        );
    }

    #[test]
    fn bad_files_are_clear_errors() {
        let scenario = Arc::new(Scenario::paper_fig3());
        for (text, needle) in [
            ("colour = 1", "unknown field"),
            ("seed = \"x\"", "invalid type"),
            ("[node]\nmode = \"fast\"", "unknown variant"),
            ("[node]\nrate_hz = -1.0", "rate_hz"),
            ("[node]\nround_timeout_ms = 0", "round_timeout_ms"),
            ("[source]\nkind = \"csv\"", "source.path"),
            ("network = \"a/b\"", "key-expression"),
            ("[zenoh]\nmode = \"hub\"", "zenoh.mode"),
            ("[limits]\nmax_abs_value = 0.0", "limits.max_abs_value"),
            ("[limits]\nmax_seq_jump = 0", "limits.max_seq_jump"),
            ("[limits]\nmax_value = 1.0", "unknown field"),
        ] {
            let message = NetworkFile::from_toml(text, "t.toml", Path::new("."))
                .unwrap_err()
                .to_string();
            assert!(message.contains(needle), "{text}: {message}");
        }
        let file = NetworkFile::from_toml("scheme = \"fast\"", "t", Path::new(".")).unwrap();
        let message = file.node_spec(scenario.clone(), 1).unwrap_err().to_string();
        assert!(message.contains("not in scenario"), "{message}");
        let file = NetworkFile::from_toml("", "t", Path::new(".")).unwrap();
        let message = file.node_spec(scenario.clone(), 8).unwrap_err().to_string();
        assert!(message.contains("1..=7"), "{message}");
        let file = NetworkFile::from_toml("[source]\ntarget = [1.0]", "t", Path::new(".")).unwrap();
        let message = file.node_spec(scenario, 1).unwrap_err().to_string();
        assert!(message.contains("m = 6"), "{message}");
    }

    #[derive(Debug, Default, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields, default)]
    struct Section {
        listen: String,
    }

    #[test]
    fn the_control_table_is_passed_through() {
        let file = NetworkFile::from_toml(
            "[control]\nlisten = \"0.0.0.0:9\"",
            "t.toml",
            Path::new("."),
        )
        .unwrap();
        let s: Section = file.control_section().unwrap();
        assert_eq!(s.listen, "0.0.0.0:9");
        let none = NetworkFile::from_toml("", "t.toml", Path::new(".")).unwrap();
        assert_eq!(
            none.control_section::<Section>().unwrap(),
            Section::default()
        );
        let bad = NetworkFile::from_toml("[control]\nport = 1", "t.toml", Path::new(".")).unwrap();
        let e = bad.control_section::<Section>().unwrap_err().to_string();
        assert!(
            e.contains("t.toml") && e.contains("[control]") && e.contains("port"),
            "{e}"
        );
    }

    #[test]
    fn routers_are_listed_by_every_client_from_its_own_share() {
        use diffusion_security::{Identity, RouterName};
        let text = "[routers]\na = \"tls/h1:7447\"\nb = \"tls/h2:7447\"\nc = \"tls/h3:7447\"";
        let file = NetworkFile::from_toml(text, "t.toml", Path::new(".")).unwrap();
        let names: Vec<&str> = vec!["a", "b", "c"];
        let got: Vec<String> = file
            .router_names()
            .iter()
            .map(|n| n.as_str().into())
            .collect();
        assert_eq!(got, names);
        let (h1, h2, h3) = ("tls/h1:7447", "tls/h2:7447", "tls/h3:7447");
        assert_eq!(file.connect_for(&Identity::Node(1)), [h1, h2, h3]);
        assert_eq!(file.connect_for(&Identity::Node(2)), [h2, h3, h1]);
        assert_eq!(file.connect_for(&Identity::Node(6)), [h3, h1, h2]);
        assert_eq!(file.connect_for(&Identity::Control), [h1, h2, h3]);
        let b = Identity::Router(RouterName::new("b").unwrap());
        assert_eq!(file.connect_for(&b), [h1, h3]);
        // an explicit connect wins for clients
        let text = format!("{text}\n[zenoh]\nconnect = [\"tls/x:1\"]");
        let file = NetworkFile::from_toml(&text, "t.toml", Path::new(".")).unwrap();
        assert_eq!(file.connect_for(&Identity::Node(2)), ["tls/x:1"]);
        assert_eq!(file.connect_for(&b), [h1, h3]);
        for (bad, needle) in [
            ("[routers]\nA = \"tls/h:1\"", "router's name"),
            ("[routers]\na = \"h:1\"", "expected an endpoint"),
            ("[routers]\na = \"tls/h\"", "expected an endpoint"),
        ] {
            let e = NetworkFile::from_toml(bad, "t.toml", Path::new(".")).unwrap_err();
            assert!(e.to_string().contains(needle), "{bad}: {e}");
        }
    }

    #[test]
    fn zenoh_keys_override_the_defaults() {
        let section = ZenohSection {
            mode: Some("client".into()),
            connect: vec!["tcp/127.0.0.1:7447".into()],
            ..Default::default()
        };
        let config = section.zenoh_config().unwrap();
        let json = format!("{config}");
        assert!(json.contains("client"), "{json}");
        assert!(json.contains("tcp/127.0.0.1:7447"), "{json}");
        let missing = ZenohSection {
            config_file: Some("/nonexistent/zenoh.json5".into()),
            ..Default::default()
        };
        assert!(matches!(
            missing.zenoh_config(),
            Err(ConfigFileError::Zenoh(_))
        ));
    }
}
