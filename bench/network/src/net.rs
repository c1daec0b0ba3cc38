//! Zenoh sessions on loopback for the benchmarks: the clique of the node tests
//! ([`diffusion_node::loopback`]), and closing sessions with a bound.

use std::time::Duration;

use anyhow::Result;
use zenoh::Session;

/// How long closing one session may take (zenoh's `close` can block for ~10 s).
const CLOSE_TIMEOUT: Duration = Duration::from_secs(5);

/// `n` peer sessions in a TCP clique on loopback.
pub async fn clique(n: usize) -> Result<Vec<Session>> {
    Ok(diffusion_node::loopback::clique(n).await?.0)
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
