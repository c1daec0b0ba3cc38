//! Zenoh sessions on loopback, for everything that starts nodes on one machine without a
//! deployment's network file: the in-process harness, the benchmarks and the tests. One place
//! for the three things each of them did by itself: a free port, a plain peer's configuration
//! (multicast scouting off: only the links given; callers add their own keys with [`set`]), and
//! opening a session on a fresh port, retried when another process takes the port between the
//! probe and zenoh's bind.

use thiserror::Error;
use zenoh::Session;

/// How many fresh ports [`open_on_free_port`] tries.
pub const OPEN_ATTEMPTS: usize = 10;

#[derive(Debug, Error)]
pub enum LoopbackError {
    #[error("no free loopback port: {0}")]
    Port(#[from] std::io::Error),
    #[error("zenoh config {key} = {value}: {reason}")]
    Config {
        key: &'static str,
        value: String,
        reason: String,
    },
    #[error("could not open a session on {endpoint} after {attempts} attempts: {reason}")]
    Open {
        endpoint: String,
        attempts: usize,
        reason: String,
    },
}

/// A loopback TCP port free right now (whoever gets it binds it a moment later).
pub fn free_port() -> std::io::Result<u16> {
    std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()
        .map(|a| a.port())
}

/// A peer that listens on `listen` and connects to `connect`, multicast scouting off (zenoh's
/// other defaults kept: `open` returns once the links are up).
pub fn peer_config(listen: &[String], connect: &[String]) -> Result<zenoh::Config, LoopbackError> {
    let json = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    let mut config = zenoh::Config::default();
    for (key, value) in [
        ("mode", r#""peer""#.to_string()),
        ("scouting/multicast/enabled", "false".into()),
        ("listen/endpoints", json(listen)),
        ("connect/endpoints", json(connect)),
    ] {
        set(&mut config, key, value)?;
    }
    Ok(config)
}

/// Sets one key of `config` (JSON5 `value`).
pub fn set(
    config: &mut zenoh::Config,
    key: &'static str,
    value: String,
) -> Result<(), LoopbackError> {
    config
        .insert_json5(key, &value)
        .map_err(|e| LoopbackError::Config {
            key,
            value,
            reason: e.to_string(),
        })
}

/// Opens the session `config(endpoint)` makes on a fresh `scheme/127.0.0.1:port` (`tcp`,
/// `tls`): `(session, endpoint)`.
pub async fn open_on_free_port<E, C>(scheme: &str, config: C) -> Result<(Session, String), E>
where
    E: From<LoopbackError>,
    C: Fn(&str) -> Result<zenoh::Config, E>,
{
    let mut last = (String::new(), String::new());
    for _ in 0..OPEN_ATTEMPTS {
        let endpoint = format!(
            "{scheme}/127.0.0.1:{}",
            free_port().map_err(LoopbackError::from)?
        );
        match zenoh::open(config(&endpoint)?).await {
            Ok(session) => return Ok((session, endpoint)),
            Err(e) => last = (endpoint, e.to_string()),
        }
    }
    Err(LoopbackError::Open {
        endpoint: last.0,
        attempts: OPEN_ATTEMPTS,
        reason: last.1,
    }
    .into())
}

/// A plain peer listening on a fresh loopback TCP port and connected to `connect`.
pub async fn open_peer(connect: &[String]) -> Result<(Session, String), LoopbackError> {
    open_on_free_port::<LoopbackError, _>("tcp", |endpoint| {
        peer_config(&[endpoint.to_string()], connect)
    })
    .await
}

/// `n` plain peers in a loopback TCP clique (each connects to those before it), with their
/// endpoints. On an error the sessions opened so far are dropped.
pub async fn clique(n: usize) -> Result<(Vec<Session>, Vec<String>), LoopbackError> {
    let mut sessions = Vec::with_capacity(n);
    let mut endpoints: Vec<String> = Vec::with_capacity(n);
    for _ in 0..n {
        let (session, endpoint) = open_peer(&endpoints).await?;
        sessions.push(session);
        endpoints.push(endpoint);
    }
    Ok((sessions, endpoints))
}
