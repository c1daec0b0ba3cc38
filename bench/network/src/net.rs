//! Zenoh sessions on loopback: peers listening on free TCP ports, each connected to every one
//! opened before it (a clique), multicast scouting off: the setup of the node tests.

use std::time::Duration;

use anyhow::{Context, Result, anyhow};
use zenoh::Session;

/// How long closing one session may take (zenoh's `close` can block for ~10 s).
const CLOSE_TIMEOUT: Duration = Duration::from_secs(5);

/// How often a port taken between the probe and zenoh's bind is retried.
pub(crate) const OPEN_ATTEMPTS: usize = 10;

pub(crate) fn free_port() -> Result<u16> {
    let listener =
        std::net::TcpListener::bind("127.0.0.1:0").context("probing a free loopback port")?;
    Ok(listener.local_addr()?.port())
}

fn peer_config(endpoint: &str, connect: &[String]) -> Result<zenoh::Config> {
    let mut config = zenoh::Config::default();
    let set = |config: &mut zenoh::Config, key: &str, value: &str| {
        config
            .insert_json5(key, value)
            .map_err(|e| anyhow!("zenoh config {key} = {value}: {e}"))
    };
    set(&mut config, "mode", r#""peer""#)?;
    set(&mut config, "scouting/multicast/enabled", "false")?;
    set(
        &mut config,
        "listen/endpoints",
        &serde_json::to_string(&[endpoint])?,
    )?;
    set(
        &mut config,
        "connect/endpoints",
        &serde_json::to_string(connect)?,
    )?;
    Ok(config)
}

/// `n` peer sessions in a TCP clique on loopback.
pub async fn clique(n: usize) -> Result<Vec<Session>> {
    let mut sessions = Vec::with_capacity(n);
    let mut endpoints: Vec<String> = Vec::with_capacity(n);
    for index in 0..n {
        let mut attempt = 1;
        let (session, endpoint) = loop {
            let endpoint = format!("tcp/127.0.0.1:{}", free_port()?);
            match zenoh::open(peer_config(&endpoint, &endpoints)?).await {
                Ok(s) => break (s, endpoint),
                Err(e) if attempt < OPEN_ATTEMPTS => {
                    attempt += 1;
                    eprintln!("netbench: retrying zenoh::open on {endpoint}: {e}");
                }
                Err(e) => {
                    close_all(sessions).await;
                    return Err(anyhow!(
                        "zenoh::open of session {} on {endpoint}: {e}",
                        index + 1
                    ));
                }
            }
        };
        endpoints.push(endpoint);
        sessions.push(session);
    }
    Ok(sessions)
}

/// Closes the sessions, each bounded by a timeout.
pub async fn close_all(sessions: Vec<Session>) {
    for s in sessions {
        match tokio::time::timeout(CLOSE_TIMEOUT, s.close()).await {
            Ok(Ok(())) => {}
            Ok(Err(e)) => eprintln!("netbench: closing a zenoh session: {e}"),
            Err(_) => {
                eprintln!("netbench: closing a zenoh session timed out after {CLOSE_TIMEOUT:?}")
            }
        }
    }
}
