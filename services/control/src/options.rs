//! How the service runs: [`ApiOptions`] for code, [`ControlSection`] for a configuration file.
//!
//! `ControlSection` is the `[control]` table a network file (or `diffusion control --config
//! FILE`) can embed: serde only, `deny_unknown_fields`, every key optional, durations in
//! seconds with the unit in the name. The token may come from the environment
//! (`token_env`) so that it need not sit in a file.

use std::time::Duration;

use serde::Deserialize;

use crate::state::StartError;

/// The address the API listens on by default (docs/contract.md).
pub const DEFAULT_LISTEN: &str = "127.0.0.1:8080";

/// How the API runs.
#[derive(Debug, Clone, PartialEq)]
pub struct ApiOptions {
    /// When set, every mutation needs `Authorization: Bearer <token>`.
    pub token: Option<String>,
    /// How long a change waits for the live nodes' acknowledgements.
    pub apply_timeout: Duration,
    /// Any request is answered (503) after this long; must exceed `apply_timeout`.
    pub request_timeout: Duration,
    /// Where every accepted version is kept ([`crate::state_file`]); `None`: nowhere (a
    /// restart starts again from the network file's version 0).
    pub state_file: Option<crate::state_file::StateFile>,
    /// Version 0's telemetry rate, in reports per second per node: what the nodes run before
    /// any change (the network file's `[node] telemetry_hz`).
    pub telemetry_hz: f64,
    /// The service's link to the zenoh routers, when it is a client of them (read at each
    /// request): `/healthz` answers 503 with the reason while there is none, `/metrics`
    /// counts the losses.
    pub router_link: Option<RouterLinkProbe>,
    /// The service's own certificate (secured deployments): `/metrics` gives its seconds to
    /// expiry beside the nodes'.
    pub own_certificate: Option<CertificateExpiry>,
}

/// An identity's certificate and when it expires.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CertificateExpiry {
    /// Its common name (`control`, `node-3`).
    pub identity: String,
    pub not_after: std::time::SystemTime,
}

/// What a client of the routers knows of its link right now.
#[derive(Debug, Clone, PartialEq)]
pub struct RouterLinkHealth {
    pub linked: bool,
    /// Links lost since the service started.
    pub losses: u64,
    /// Why there is no link, since when (`None` while linked).
    pub problem: Option<String>,
}

/// Reads the service's [`RouterLinkHealth`] (the binary's zenoh session knows it).
#[derive(Clone)]
pub struct RouterLinkProbe(pub std::sync::Arc<dyn Fn() -> RouterLinkHealth + Send + Sync>);

impl PartialEq for RouterLinkProbe {
    /// The same probe (the options of one service compare equal).
    fn eq(&self, other: &Self) -> bool {
        std::sync::Arc::ptr_eq(&self.0, &other.0)
    }
}

impl std::fmt::Debug for RouterLinkProbe {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_tuple("RouterLinkProbe").field(&(self.0)()).finish()
    }
}

/// The environment variable that holds the API token when nothing else names one
/// (`diffusion run`, and `diffusion control` whose `[control]` section names none).
pub const TOKEN_ENV: &str = "DIFFUSION_API_TOKEN";

/// The token in [`TOKEN_ENV`], when it is set and not empty.
pub fn token_from_env() -> Option<String> {
    std::env::var(TOKEN_ENV).ok().filter(|t| !t.is_empty())
}

impl Default for ApiOptions {
    fn default() -> Self {
        Self {
            token: None,
            apply_timeout: Duration::from_secs(5),
            request_timeout: Duration::from_secs(30),
            state_file: None,
            telemetry_hz: diffusion_proto::telemetry::DEFAULT_TELEMETRY_HZ,
            router_link: None,
            own_certificate: None,
        }
    }
}

/// The `[control]` table of a configuration file.
///
/// ```toml
/// [control]
/// listen = "127.0.0.1:8080"          # address of the REST API
/// token_env = "DIFFUSION_API_TOKEN"  # or: token = "...", or token_file = "certs/token" (one)
/// apply_timeout_secs = 5.0           # how long a change waits for the nodes' acks
/// request_timeout_secs = 30.0        # any request is answered within this
/// state_file = "state/control.json"  # every accepted version, loaded at start
/// ```
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlSection {
    pub listen: String,
    /// The bearer token itself.
    pub token: Option<String>,
    /// The name of an environment variable holding the token.
    pub token_env: Option<String>,
    /// A file holding the token (what `diffusion certs` writes), surrounding whitespace
    /// ignored.
    pub token_file: Option<std::path::PathBuf>,
    pub apply_timeout_secs: f64,
    pub request_timeout_secs: f64,
    /// Where the service keeps the version it runs, so that a restart comes back to it.
    pub state_file: Option<std::path::PathBuf>,
}

impl Default for ControlSection {
    fn default() -> Self {
        let defaults = ApiOptions::default();
        Self {
            listen: DEFAULT_LISTEN.to_string(),
            token: None,
            token_env: None,
            token_file: None,
            apply_timeout_secs: defaults.apply_timeout.as_secs_f64(),
            request_timeout_secs: defaults.request_timeout.as_secs_f64(),
            state_file: None,
        }
    }
}

impl ControlSection {
    /// The options, with the token read from `token_env` if named. The timeouts' relation and
    /// an empty token are checked by [`ControlState::new`](crate::ControlState::new).
    pub fn options(&self) -> Result<ApiOptions, StartError> {
        self.options_with(|name| std::env::var(name).ok())
    }

    /// [`options`](Self::options) with the environment given (for tests).
    pub fn options_with(
        &self,
        env: impl Fn(&str) -> Option<String>,
    ) -> Result<ApiOptions, StartError> {
        let token = match (&self.token, &self.token_env, &self.token_file) {
            (Some(token), None, None) => Some(token.clone()),
            (None, Some(name), None) => {
                Some(env(name).ok_or_else(|| StartError::MissingTokenEnv(name.clone()))?)
            }
            (None, None, Some(path)) => Some(
                std::fs::read_to_string(path)
                    .map_err(|e| StartError::TokenFile(format!("{}: {e}", path.display())))?
                    .trim()
                    .to_string(),
            ),
            (None, None, None) => None,
            _ => return Err(StartError::TwoTokens),
        };
        Ok(ApiOptions {
            token,
            apply_timeout: seconds("apply_timeout_secs", self.apply_timeout_secs)?,
            request_timeout: seconds("request_timeout_secs", self.request_timeout_secs)?,
            // the file's path here, the network name from the network file: see
            // `diffusion control`, which joins them into a `StateFile`
            state_file: None,
            // the network file's `[node] telemetry_hz`: `diffusion control` sets it
            ..ApiOptions::default()
        })
    }
}

fn seconds(what: &'static str, value: f64) -> Result<Duration, StartError> {
    if !(value.is_finite() && value > 0.0) {
        return Err(StartError::BadDuration { what, value });
    }
    Duration::try_from_secs_f64(value).map_err(|_| StartError::BadDuration { what, value })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sections() {
        let s: ControlSection = serde_json::from_str("{}").unwrap();
        assert_eq!(s, ControlSection::default());
        assert_eq!(s.options().unwrap(), ApiOptions::default());
        let s: ControlSection =
            serde_json::from_str(r#"{"token_env": "T", "apply_timeout_secs": 0.5}"#).unwrap();
        let o = s
            .options_with(|n| (n == "T").then(|| "abc".to_string()))
            .unwrap();
        assert_eq!(o.token.as_deref(), Some("abc"));
        assert_eq!(o.apply_timeout, Duration::from_millis(500));
        assert_eq!(
            s.options_with(|_| None),
            Err(StartError::MissingTokenEnv("T".into()))
        );
        let both: ControlSection =
            serde_json::from_str(r#"{"token_env": "T", "token": "x"}"#).unwrap();
        assert_eq!(both.options(), Err(StartError::TwoTokens));
        let bad: ControlSection = serde_json::from_str(r#"{"request_timeout_secs": -1}"#).unwrap();
        assert!(matches!(bad.options(), Err(StartError::BadDuration { .. })));
        assert!(serde_json::from_str::<ControlSection>(r#"{"port": 1}"#).is_err());
    }
}
