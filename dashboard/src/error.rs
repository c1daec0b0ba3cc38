//! What can stop the dashboard. Bad network input never does: it is counted (see
//! [`crate::DashboardStats::malformed`]).

use std::net::SocketAddr;
use std::time::Duration;

use thiserror::Error;

#[derive(Debug, Error)]
pub enum DashboardError {
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("rerun: {0}")]
    Rerun(#[from] rerun::RecordingStreamError),
    #[error("cannot bind {addr}: {source}")]
    Port {
        addr: SocketAddr,
        #[source]
        source: std::io::Error,
    },
    #[error("{what} did not listen on {addr} within {waited:?}")]
    NotListening {
        what: &'static str,
        addr: SocketAddr,
        waited: Duration,
    },
    #[error("cannot spawn the rerun viewer: {0}")]
    Spawn(String),
    #[error("cannot serve the web viewer: {0}")]
    WebViewer(String),
    #[error(
        "no `rerun` viewer on PATH (`pip install rerun-sdk==0.36.3` brings one); serve the web viewer instead"
    )]
    NoViewer,
    #[error("the scenario has no nodes")]
    NoNodes,
    #[error("the logging thread: {0}")]
    Thread(String),
}

pub(crate) fn zenoh_err(e: impl std::fmt::Display) -> DashboardError {
    DashboardError::Zenoh(e.to_string())
}
