//! The control service's state: the current version, and the one path by which it changes.
//!
//! Readers take the current `Arc<Versioned<ValidConfig>>` and never wait. Changes are
//! serialized by one writer lock held from the `If-Match` check to the end of the
//! distribution, so versions reach the nodes one at a time and in order, and a concurrent
//! change sees the version before it (and gets 409 if it named an older one).
//!
//! **Semantics of a change.** The new config is validated first; a refusal changes nothing.
//! Once valid it *is* the current version (version + 1), and only then is it distributed. If
//! some live node does not acknowledge within the apply timeout the answer is 504 naming it,
//! but the version stays accepted: the laggards switch to it when they catch up (late joiners
//! fetch the current config), and a retry is not needed — re-sending would only add a version.
//! The work runs in its own task, so a client that disconnects (or the request timeout)
//! cannot cut a change in half.

use std::sync::{Arc, RwLock};
use std::time::Duration;

use diffusion_estimator::Scenario;
use thiserror::Error;
use tokio::sync::Mutex;

use crate::config::{NetworkConfig, Versioned};
use crate::error::ApiError;
use crate::nodes::{ApplyOutcome, Nodes};
use crate::options::ApiOptions;
use crate::validate::{self, Invalid, ValidConfig};

/// Why the service cannot start.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum StartError {
    #[error("the initial configuration is invalid: {0}")]
    Invalid(#[from] Invalid),
    #[error("the API token is empty (leave it unset to allow unauthenticated changes)")]
    EmptyToken,
    #[error(
        "the request timeout ({request:?}) must exceed the apply timeout ({apply:?}), or changes would be cut off while waiting for the nodes"
    )]
    Timeouts { apply: Duration, request: Duration },
    #[error("{what} must be a positive, finite number of seconds, got {value}")]
    BadDuration { what: &'static str, value: f64 },
    #[error("give the API token as one of `token`, `token_env` or `token_file`")]
    TwoTokens,
    #[error("cannot read the API token file {0}")]
    TokenFile(String),
    #[error("the API token environment variable {0} is not set (or not Unicode)")]
    MissingTokenEnv(String),
    #[error("the initial configuration is for {config} nodes but the network reports node {node}")]
    NodeOutOfRange { config: usize, node: usize },
    /// The state file cannot be read, is not valid, or cannot be written (the message names
    /// it).
    #[error("{0}")]
    State(String),
}

/// The version a service starts at: the one its state file holds, else scheme `scheme` of
/// `scenario` as version 0, which is then written to the state file (so that a state file
/// that cannot be written is an error at start, not at the first change).
pub fn initial_version(
    scenario: &Arc<Scenario>,
    scheme: usize,
    options: &ApiOptions,
) -> Result<Versioned<ValidConfig>, StartError> {
    if let Some(stored) = stored_version(scenario, options)? {
        return Ok(stored);
    }
    let initial = Versioned {
        version: 0,
        config: validate::initial(scenario, scheme)?.with_telemetry_hz(options.telemetry_hz)?,
    };
    persist(&initial, options)?;
    Ok(initial)
}

/// The version the state file of `options` holds (`None`: no state file, or none yet).
pub fn stored_version(
    scenario: &Arc<Scenario>,
    options: &ApiOptions,
) -> Result<Option<Versioned<ValidConfig>>, StartError> {
    let Some(file) = &options.state_file else {
        return Ok(None);
    };
    let stored = file
        .load(scenario, options.telemetry_hz)
        .map_err(|e| StartError::State(e.to_string()))?;
    if let Some(v) = &stored {
        tracing::info!(
            version = v.version,
            scheme = %v.config.scheme(),
            file = %file.path().display(),
            "configuration loaded from the state file"
        );
    }
    Ok(stored)
}

/// Writes `v` to the state file of `options`, if it has one.
pub fn persist(v: &Versioned<ValidConfig>, options: &ApiOptions) -> Result<(), StartError> {
    match &options.state_file {
        Some(file) => file.save(v).map_err(|e| StartError::State(e.to_string())),
        None => Ok(()),
    }
}

/// Which versions a change may apply to (`If-Match`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Expect {
    /// No `If-Match`, or `If-Match: *`.
    Any,
    /// The change applies only if the current version is one of these.
    OneOf(Vec<u64>),
}

/// An accepted change.
#[derive(Debug, Clone)]
pub struct Change {
    /// The new current version.
    pub config: Arc<Versioned<ValidConfig>>,
    /// What the nodes did with it.
    pub outcome: ApplyOutcome,
}

/// Shared by every handler (cheap to clone).
#[derive(Clone)]
pub struct ControlState {
    inner: Arc<Inner>,
}

struct Inner {
    current: RwLock<Arc<Versioned<ValidConfig>>>,
    writer: Mutex<()>,
    nodes: Arc<dyn Nodes>,
    options: ApiOptions,
}

impl ControlState {
    /// A service holding `initial` (usually version 0, what the nodes were started with).
    pub fn new(
        initial: Versioned<ValidConfig>,
        nodes: Arc<dyn Nodes>,
        options: ApiOptions,
    ) -> Result<Self, StartError> {
        if options.token.as_deref() == Some("") {
            return Err(StartError::EmptyToken);
        }
        if options.request_timeout <= options.apply_timeout {
            return Err(StartError::Timeouts {
                apply: options.apply_timeout,
                request: options.request_timeout,
            });
        }
        let n = initial.config.nodes();
        if let Some(node) = nodes.live().iter().find(|l| !(1..=n).contains(&l.id)) {
            return Err(StartError::NodeOutOfRange {
                config: n,
                node: node.id,
            });
        }
        Ok(Self {
            inner: Arc::new(Inner {
                current: RwLock::new(Arc::new(initial)),
                writer: Mutex::new(()),
                nodes,
                options,
            }),
        })
    }

    /// A service running scheme `scheme` (an index) of `scenario` at version 0, or at the
    /// version its state file holds ([`initial_version`]).
    pub fn from_scenario(
        scenario: Arc<Scenario>,
        scheme: usize,
        nodes: Arc<dyn Nodes>,
        options: ApiOptions,
    ) -> Result<Self, StartError> {
        let initial = initial_version(&scenario, scheme, &options)?;
        Self::new(initial, nodes, options)
    }

    /// The current version.
    pub fn current(&self) -> Arc<Versioned<ValidConfig>> {
        let guard = self.inner.current.read().unwrap_or_else(|e| e.into_inner());
        Arc::clone(&guard)
    }

    pub fn nodes(&self) -> &Arc<dyn Nodes> {
        &self.inner.nodes
    }

    pub fn options(&self) -> &ApiOptions {
        &self.inner.options
    }

    /// Number of nodes `N`.
    pub fn node_count(&self) -> usize {
        self.current().config.nodes()
    }

    /// Changes the configuration: checks `expect` against the current version, builds the new
    /// config from the current one with `build`, validates it, makes it current and
    /// distributes it (see the module docs for what a timeout means).
    pub async fn change<F>(&self, expect: Expect, build: F) -> Result<Change, ApiError>
    where
        F: FnOnce(&NetworkConfig) -> Result<NetworkConfig, ApiError> + Send + 'static,
    {
        let inner = Arc::clone(&self.inner);
        let task = tokio::spawn(async move {
            let _writer = inner.writer.lock().await;
            let current = {
                let guard = inner.current.read().unwrap_or_else(|e| e.into_inner());
                Arc::clone(&guard)
            };
            if let Expect::OneOf(versions) = &expect
                && !versions.contains(&current.version)
            {
                let named = versions
                    .iter()
                    .map(u64::to_string)
                    .collect::<Vec<_>>()
                    .join(", ");
                return Err(ApiError::new(
                    axum::http::StatusCode::CONFLICT,
                    "version_conflict",
                    format!(
                        "If-Match names version {named}, but the current version is {}: GET it (its ETag is \"{}\") and retry",
                        current.version, current.version
                    ),
                ));
            }
            let next = build(current.config.config())?;
            let scenario = Arc::clone(current.config.base());
            // The analysis is numerical (eigenvalues, Stein solves): it has its own work bound,
            // and it is also bounded in time here so that a slow machine cannot hold the writer
            // lock for good. On a timeout it is cancelled and waited for (it stops at its next
            // matrix product), so no CPU-bound work outlives the answer and the next change
            // starts on an idle core.
            let limit = inner
                .options
                .request_timeout
                .saturating_sub(inner.options.apply_timeout);
            let cancel = Arc::new(std::sync::atomic::AtomicBool::new(false));
            let mut analysis = {
                let cancel = Arc::clone(&cancel);
                tokio::task::spawn_blocking(move || {
                    validate::validate_within(next, &scenario, &cancel)
                })
            };
            let valid = match tokio::time::timeout(limit, &mut analysis).await {
                Ok(joined) => {
                    joined.map_err(|e| ApiError::internal(format!("validation failed: {e}")))??
                }
                Err(_) => {
                    cancel.store(true, std::sync::atomic::Ordering::Relaxed);
                    let _ = analysis.await;
                    return Err(ApiError::unavailable(
                        "analysis_timeout",
                        format!(
                            "the stability analysis of this configuration did not finish within {} s and was stopped; refused, nothing changed",
                            limit.as_secs_f64()
                        ),
                    ));
                }
            };
            // Above anything a node runs too: after a restart of this service its own count
            // starts again at 0 while the nodes may run version 3; a new change must still be
            // newer for them (or they would ignore it while their telemetry "acknowledged" it).
            // Only versions within the nodes' own plausibility bound count (a forged report of
            // u64::MAX must not take the numbering over), and the next one is checked.
            let ceiling = current
                .version
                .saturating_add(diffusion_estimator::limits::DEFAULT_MAX_VERSION_JUMP);
            let newest = inner
                .nodes
                .live()
                .iter()
                .map(|n| n.config_version)
                .filter(|&v| v <= ceiling)
                .max()
                .unwrap_or(0);
            let next = current.version.max(newest).checked_add(1).ok_or_else(|| {
                ApiError::unavailable(
                    "versions_exhausted",
                    "no configuration version is left above the current one",
                )
            })?;
            let version = Arc::new(Versioned {
                version: next,
                config: valid,
            });
            // durable before it is current or distributed: a version the service could lose
            // in a restart is never handed to a node
            if let Some(file) = inner.options.state_file.clone() {
                let stored = Arc::clone(&version);
                tokio::task::spawn_blocking(move || file.save(&stored))
                    .await
                    .map_err(|e| ApiError::internal(format!("writing the state file: {e}")))?
                    .map_err(|e| {
                        tracing::warn!("{e}");
                        ApiError::unavailable(
                            "state_unwritable",
                            format!("{e}; the change is refused and nothing changed"),
                        )
                    })?;
            }
            *inner.current.write().unwrap_or_else(|e| e.into_inner()) = Arc::clone(&version);
            tracing::info!(
                version = version.version,
                scheme = %version.config.scheme(),
                "configuration accepted"
            );
            let mut outcome = inner
                .nodes
                .apply(Arc::clone(&version), inner.options.apply_timeout)
                .await;
            for list in [
                &mut outcome.applied,
                &mut outcome.pending,
                &mut outcome.not_live,
            ] {
                list.sort_unstable();
                list.dedup();
            }
            outcome.set_revoked(&version.config.config().revoked);
            if !outcome.is_complete() {
                tracing::warn!(
                    version = version.version,
                    pending = ?outcome.pending,
                    "configuration not applied by every live node in time"
                );
            }
            Ok(Change {
                config: version,
                outcome,
            })
        });
        task.await
            .map_err(|e| ApiError::internal(format!("the change failed: {e}")))?
    }
}
