//! [`ZenohNodes::new`]: the declarations of the module docs' table (subscribers, `config`
//! publisher and queryable, the reconciliation task), taken down again on drop, and why that fails.

use std::sync::{Arc, Mutex, RwLock};

use diffusion_proto::Keys;
use prost::Message;
use thiserror::Error;
use tokio::sync::watch;
use zenoh::Session;
use zenoh::bytes::ZBytes;
use zenoh::handlers::RingChannel;
use zenoh::key_expr::KeyExpr;

use super::distribute::reconcile;
use super::seen::Seen;
use super::shared::{Current, Shared};
use super::{QUERY_QUEUE, ZenohNodes, to_proto};
use crate::config::Versioned;
use crate::validate::ValidConfig;

/// Why [`ZenohNodes::new`] failed.
#[derive(Debug, Error)]
pub enum ZenohNodesError {
    #[error(
        "network name {name:?} cannot be used in key expressions: {reason} (use letters, digits, '-', '_', '.')"
    )]
    BadNetwork { name: String, reason: String },
    #[error("the initial configuration is for {config} nodes, but the network has {nodes}")]
    NodeCount { config: usize, nodes: usize },
    #[error("a network needs at least one node")]
    NoNodes,
    #[error("declaring {what} on zenoh failed: {message}")]
    Zenoh { what: &'static str, message: String },
}

fn zenoh_err(what: &'static str) -> impl FnOnce(zenoh::Error) -> ZenohNodesError {
    move |e| ZenohNodesError::Zenoh {
        what,
        message: e.to_string(),
    }
}

pub(super) fn check_network(name: &str) -> Result<(), ZenohNodesError> {
    let bad = |reason: &str| ZenohNodesError::BadNetwork {
        name: name.to_string(),
        reason: reason.to_string(),
    };
    if name.is_empty() {
        return Err(bad("it is empty"));
    }
    if let Some(c) = name.chars().find(|c| "/*$?#".contains(*c)) {
        return Err(bad(&format!("it contains {c:?}")));
    }
    KeyExpr::try_from(format!("diffusion/{name}/config"))
        .map(drop)
        .map_err(|e| bad(&e.to_string()))
}

impl Drop for ZenohNodes {
    fn drop(&mut self) {
        // The task owns the queryable: aborting it undeclares it.
        self.queryable.abort();
        self.reconcile.abort();
    }
}

impl ZenohNodes {
    /// Declares the subscribers, the `config` publisher and queryable for network `network`
    /// of `nodes` nodes, serving `initial` (usually version 0) until the first
    /// [`Nodes::apply`](crate::nodes::Nodes::apply). Must run inside a multi-thread tokio runtime.
    pub async fn new(
        session: &Session,
        network: &str,
        nodes: usize,
        initial: Arc<Versioned<ValidConfig>>,
    ) -> Result<Self, ZenohNodesError> {
        check_network(network)?;
        if nodes == 0 {
            return Err(ZenohNodesError::NoNodes);
        }
        if initial.config.nodes() != nodes {
            return Err(ZenohNodesError::NodeCount {
                config: initial.config.nodes(),
                nodes,
            });
        }
        let keys = Keys::new(network);
        let bytes = ZBytes::from(to_proto(&initial).encode_to_vec());
        let shared = Arc::new(Shared {
            keys: keys.clone(),
            nodes: Mutex::new((0..nodes).map(|_| Seen::default()).collect()),
            changed: watch::Sender::new(0),
            current: RwLock::new(Current {
                config: initial,
                bytes,
            }),
        });

        let mut subscribers = Vec::with_capacity(3);
        let s = Arc::clone(&shared);
        subscribers.push(
            session
                .liveliness()
                .declare_subscriber(keys.all_alive())
                .history(true)
                .callback(move |sample| s.on_alive(&sample))
                .await
                .map_err(zenoh_err("the liveliness subscriber"))?,
        );
        let s = Arc::clone(&shared);
        subscribers.push(
            session
                .declare_subscriber(keys.all_acks())
                .callback(move |sample| s.on_ack(&sample))
                .await
                .map_err(zenoh_err("the ack subscriber"))?,
        );
        let s = Arc::clone(&shared);
        subscribers.push(
            session
                .declare_subscriber(keys.all_telemetry())
                .callback(move |sample| s.on_telemetry(&sample))
                .await
                .map_err(zenoh_err("the telemetry subscriber"))?,
        );
        let publisher = Arc::new(
            session
                .declare_publisher(keys.config())
                .await
                .map_err(zenoh_err("the config publisher"))?,
        );
        let queryable = session
            .declare_queryable(keys.config())
            .with(RingChannel::new(QUERY_QUEUE))
            .await
            .map_err(zenoh_err("the config queryable"))?;
        let queryable = {
            let shared = Arc::clone(&shared);
            let key = keys.config();
            tokio::spawn(async move {
                while let Ok(query) = queryable.recv_async().await {
                    let (config, bytes) = shared.current();
                    match query.reply(key.as_str(), bytes).await {
                        Ok(()) => tracing::debug!(version = config.version, "served config"),
                        Err(e) => tracing::debug!("config reply failed: {e}"),
                    }
                }
            })
        };
        let reconcile = tokio::spawn(reconcile(Arc::clone(&shared), Arc::clone(&publisher)));
        tracing::info!(prefix = keys.prefix(), nodes, "control declared on zenoh");
        Ok(Self {
            shared,
            publisher,
            queryable,
            reconcile,
            _subscribers: subscribers,
        })
    }
}
