//! A router enforces revocation: it follows the network's configuration versions and refuses
//! the revoked identities' certificates on new links and closes the links they hold, live, in
//! the TLS link of this process (`zenoh_link_tls::set_revoked_common_names`, the project's
//! patched link, vendor/README.md).
//!
//! Why in the router: the nodes drop a revoked node's messages themselves, but only a router
//! can keep its certificate off the network (and with it whatever it would put on keys the
//! nodes do not check, a sensor's samples, an observer's queries). The ACL the router starts
//! with cannot change while it runs; the link can.
//!
//! Where the versions come from: the control service's publications on `config`, and, at
//! start, a query of `config` (the control service answers) and of `node/*/config` (every node
//! answers with the version it runs, so a router restarted while the control service is down
//! still learns the revoked set). Only a version newer than the last one taken counts; each is
//! checked like a node checks it (it decodes, fits the graph, leaves no honest node alone).

use std::time::Duration;

use diffusion_estimator::topology::Topology;
use diffusion_proto::{Keys, WireConfig};
use tokio_util::sync::CancellationToken;
use zenoh::Session;

/// How long the start-up queries wait for answers.
const QUERY_TIMEOUT: Duration = Duration::from_secs(3);

/// What the router enforces: the newest configuration version taken and its revoked set.
#[derive(Debug, Default)]
struct Enforced {
    version: Option<u64>,
    revoked: Vec<String>,
}

impl Enforced {
    /// Takes configuration `bytes` if it is newer than the one enforced and checks; logs what
    /// changed.
    fn take(&mut self, bytes: &[u8], topology: Option<&Topology>, who: &str) {
        let config = match WireConfig::decode(bytes) {
            Ok(c) => c,
            Err(e) => {
                tracing::debug!("{who}: configuration refused: {e}");
                return;
            }
        };
        if self.version.is_some_and(|v| config.version <= v) {
            return;
        }
        if let Some(t) = topology
            && let Err(e) = config.params(t)
        {
            tracing::warn!("{who}: configuration {} refused: {e}", config.version);
            return;
        }
        self.version = Some(config.version);
        if config.revoked == self.revoked {
            return;
        }
        let closed = zenoh_link_tls::set_revoked_common_names(config.revoked.iter().cloned());
        tracing::warn!(
            "{who}: configuration {} revokes {:?}: refused on new links; closed {} link(s) {closed:?}",
            config.version,
            config.revoked,
            closed.len()
        );
        self.revoked = config.revoked;
    }
}

/// Replaces the revoked common names of this process's TLS links (closing the links they
/// hold); what [`enforce`] does on a newer version. An in-process harness starts each network
/// with none, so one test's revocation does not outlive it.
pub fn set_in_process(names: Vec<String>) -> Vec<String> {
    zenoh_link_tls::set_revoked_common_names(names)
}

/// Follows the network's configuration on `session` (the router's own) and enforces its
/// revoked set until `cancel`. `topology`: the network's graph, to check versions as a node
/// does (`None`: shape checks only). `who` names the router in log lines.
pub async fn enforce(
    session: Session,
    keys: Keys,
    topology: Option<Topology>,
    who: String,
    cancel: CancellationToken,
) {
    let subscriber = match session.declare_subscriber(keys.config()).await {
        Ok(s) => s,
        Err(e) => {
            tracing::error!(
                "{who}: cannot follow the configuration, revocation is not enforced: {e}"
            );
            return;
        }
    };
    let mut enforced = Enforced::default();
    for selector in [keys.config(), format!("{}/node/*/config", keys.prefix())] {
        let replies = tokio::select! {
            _ = cancel.cancelled() => return,
            r = session
                .get(&selector)
                .consolidation(zenoh::query::ConsolidationMode::None)
                .timeout(QUERY_TIMEOUT) => r,
        };
        let Ok(replies) = replies else { continue };
        loop {
            let reply = tokio::select! {
                _ = cancel.cancelled() => return,
                r = replies.recv_async() => r,
            };
            let Ok(reply) = reply else { break };
            if let Ok(sample) = reply.into_result() {
                enforced.take(&sample.payload().to_bytes(), topology.as_ref(), &who);
            }
        }
    }
    loop {
        let sample = tokio::select! {
            _ = cancel.cancelled() => return,
            s = subscriber.recv_async() => s,
        };
        match sample {
            Ok(sample) => enforced.take(&sample.payload().to_bytes(), topology.as_ref(), &who),
            Err(_) => return,
        }
    }
}
