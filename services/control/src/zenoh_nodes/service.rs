//! The whole service on one zenoh session: [`zenoh_state`] (the control state and its
//! [`ZenohNodes`]), [`serve_zenoh`] (that, then the REST API) and why they stop ([`ServeError`]).

use std::sync::Arc;

use diffusion_estimator::Scenario;
use thiserror::Error;
use tokio::net::TcpListener;
use tokio_util::sync::CancellationToken;
use zenoh::Session;

use super::adopt::adopt_running;
use super::{ZenohNodes, ZenohNodesError};
use crate::api::serve;
use crate::config::Versioned;
use crate::nodes::Nodes;
use crate::options::ApiOptions;
use crate::state::{ControlState, StartError};

/// Why [`serve_zenoh`] (or [`zenoh_state`]) stopped.
#[derive(Debug, Error)]
pub enum ServeError {
    #[error(transparent)]
    Start(#[from] StartError),
    #[error(transparent)]
    Nodes(#[from] ZenohNodesError),
    #[error("the control API failed: {0}")]
    Io(#[from] std::io::Error),
}

/// The control state of network `network` on `session`: version 0 is scheme `scheme` (an
/// index) of `scenario`, distributed by a [`ZenohNodes`] (returned too, for callers that want
/// [`ZenohNodes::acked`] or the keys).
pub async fn zenoh_state(
    session: &Session,
    network: &str,
    scenario: Arc<Scenario>,
    scheme: usize,
    options: ApiOptions,
) -> Result<(ControlState, Arc<ZenohNodes>), ServeError> {
    // the state file's version; else what the live nodes run (a service that lost its
    // file must not take the network back to version 0); else the network file's version 0
    let initial = match crate::state::stored_version(&scenario, &options)? {
        Some(stored) => stored,
        None => {
            let initial =
                match adopt_running(session, network, &scenario, options.telemetry_hz).await {
                    Some(running) => running,
                    None => Versioned {
                        version: 0,
                        config: crate::validate::initial(&scenario, scheme)
                            .and_then(|c| c.with_telemetry_hz(options.telemetry_hz))
                            .map_err(StartError::from)?,
                    },
                };
            crate::state::persist(&initial, &options)?;
            initial
        }
    };
    let nodes = Arc::new(
        ZenohNodes::new(
            session,
            network,
            scenario.nodes(),
            Arc::new(initial.clone()),
        )
        .await?,
    );
    let state = ControlState::new(initial, Arc::clone(&nodes) as Arc<dyn Nodes>, options)?;
    Ok((state, nodes))
}

/// The whole control service: [`zenoh_state`], then the REST API on `listener` until
/// `shutdown` is cancelled (requests in flight finish; then the zenoh declarations go away).
/// What `diffusion control` and `diffusion run` call.
pub async fn serve_zenoh(
    session: &Session,
    network: &str,
    scenario: Arc<Scenario>,
    scheme: usize,
    options: ApiOptions,
    listener: TcpListener,
    shutdown: CancellationToken,
) -> Result<(), ServeError> {
    let (state, _nodes) = zenoh_state(session, network, scenario, scheme, options).await?;
    serve(listener, state, shutdown).await?;
    Ok(())
}
