//! The secured harness's routers: one unnamed `router`, or a mesh of named ones (`router-a`,
//! `router-b`, ...) as a deployment with `[routers]` runs them. Each listens on its own
//! loopback port and links to the others over mutual TLS; every client lists every router,
//! starting from its own share, so the nodes are spread over them. A router can be killed
//! and started again on the same endpoint, which is how the failover tests take one away.
//! Each enforces the network's revoked set, as `diffusion router` does.

use std::path::{Path, PathBuf};
use std::time::Duration;

use diffusion_node::loopback;
use diffusion_node::security::Deployment;
use diffusion_security::RouterName;
use tokio_util::sync::CancellationToken;
use zenoh::Session;

use crate::sessions::close;
use crate::{HarnessError, Identity};

/// How many times a restarted router tries its old endpoint (the old listener may linger).
const REOPEN_ATTEMPTS: usize = 50;

struct RouterSlot {
    who: Identity,
    endpoint: String,
    session: Option<Session>,
    /// Stops its revocation enforcer ([`diffusion_node::revocation::enforce`]).
    enforcer: Option<CancellationToken>,
}

/// The routers of a secured harness.
pub(crate) struct Routers {
    dir: PathBuf,
    network: String,
    nodes: usize,
    names: Vec<RouterName>,
    slots: Vec<RouterSlot>,
}

/// The names of `count` routers: none (the one unnamed router) for 1, `a`, `b`, ... beyond.
pub fn router_names(count: usize) -> Vec<RouterName> {
    if count <= 1 {
        return Vec::new();
    }
    (0..count)
        .map(|i| {
            let letter = char::from(b'a' + (i % 26) as u8);
            let name = if i < 26 {
                letter.to_string()
            } else {
                format!("{letter}{}", i / 26)
            };
            RouterName::new(&name).unwrap_or(RouterName::UNNAMED)
        })
        .collect()
}

impl Routers {
    /// Opens `count` routers (at least one) for `network` with the certificates in `dir`
    /// (which must hold an identity per router: [`router_names`]).
    pub(crate) async fn open(
        dir: &Path,
        network: &str,
        nodes: usize,
        count: usize,
    ) -> Result<Self, HarnessError> {
        // a revocation of an earlier network of this process does not carry over
        diffusion_node::revocation::set_in_process(Vec::new());
        let names = router_names(count);
        let mut routers = Self {
            dir: dir.to_path_buf(),
            network: network.to_string(),
            nodes,
            names: names.clone(),
            slots: Vec::new(),
        };
        let whos: Vec<Identity> = if names.is_empty() {
            vec![Identity::ROUTER]
        } else {
            names.iter().copied().map(Identity::Router).collect()
        };
        for who in whos {
            // each links to the ones already open; they link back when it restarts
            let connect = routers.endpoints();
            let (session, endpoint) = loopback::open_on_free_port("tls", |endpoint| {
                routers.config(&who, &[endpoint.to_string()], &connect)
            })
            .await?;
            let enforcer = Some(routers.enforce(&session, &who));
            routers.slots.push(RouterSlot {
                who,
                endpoint,
                session: Some(session),
                enforcer,
            });
        }
        Ok(routers)
    }

    /// Starts enforcing revocation on router `who`'s session, as `diffusion router` does.
    fn enforce(&self, session: &Session, who: &Identity) -> CancellationToken {
        let cancel = CancellationToken::new();
        tokio::spawn(diffusion_node::revocation::enforce(
            session.clone(),
            diffusion_node::Keys::new(&self.network),
            None,
            who.to_string(),
            cancel.clone(),
        ));
        cancel
    }

    /// The ACL's scope, and what every client's configuration names.
    pub(crate) fn deployment(&self) -> Deployment<'_> {
        Deployment {
            network: &self.network,
            nodes: self.nodes,
            routers: &self.names,
        }
    }

    fn config(
        &self,
        who: &Identity,
        listen: &[String],
        connect: &[String],
    ) -> Result<zenoh::Config, HarnessError> {
        diffusion_node::security::secured_config(&self.dir, who, self.deployment(), listen, connect)
            .map_err(|e| HarnessError::Zenoh(e.to_string()))
    }

    /// Every router's endpoint, in order.
    pub(crate) fn endpoints(&self) -> Vec<String> {
        self.slots.iter().map(|s| s.endpoint.clone()).collect()
    }

    /// What a client whose share is `first` connects to: every router, from `first mod R`.
    pub(crate) fn connect_for(&self, first: usize) -> Vec<String> {
        diffusion_node::starting_from(&self.endpoints(), first)
    }

    pub(crate) fn len(&self) -> usize {
        self.slots.len()
    }

    fn check(&self, i: usize) -> Result<(), HarnessError> {
        if i < self.slots.len() {
            Ok(())
        } else {
            Err(HarnessError::Zenoh(format!(
                "no router {i}: the harness has {}",
                self.slots.len()
            )))
        }
    }

    /// Whether router `i` runs.
    pub(crate) fn is_running(&self, i: usize) -> bool {
        self.slots.get(i).is_some_and(|s| s.session.is_some())
    }

    /// Router `i`'s zenoh id, while it runs.
    pub(crate) fn zid(&self, i: usize) -> Option<String> {
        self.slots
            .get(i)
            .and_then(|s| s.session.as_ref())
            .map(|s| s.zid().to_string())
    }

    /// Stops router `i` (its session closed, bounded by `timeout`): its clients lose their link.
    pub(crate) async fn kill(&mut self, i: usize, timeout: Duration) -> Result<(), HarnessError> {
        self.check(i)?;
        if let Some(cancel) = self.slots[i].enforcer.take() {
            cancel.cancel();
        }
        if let Some(session) = self.slots[i].session.take() {
            close(session, timeout).await;
        }
        Ok(())
    }

    /// Starts router `i` again on its endpoint, linked to every other router.
    pub(crate) async fn restart(&mut self, i: usize) -> Result<(), HarnessError> {
        self.check(i)?;
        if self.slots[i].session.is_some() {
            return Ok(());
        }
        let others: Vec<String> = self
            .slots
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .map(|(_, s)| s.endpoint.clone())
            .collect();
        let (who, endpoint) = (self.slots[i].who, self.slots[i].endpoint.clone());
        let mut reason = String::new();
        for _ in 0..REOPEN_ATTEMPTS {
            match zenoh::open(self.config(&who, std::slice::from_ref(&endpoint), &others)?).await {
                Ok(session) => {
                    self.slots[i].enforcer = Some(self.enforce(&session, &who));
                    self.slots[i].session = Some(session);
                    return Ok(());
                }
                Err(e) => reason = e.to_string(),
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        Err(HarnessError::Open {
            endpoint,
            attempts: REOPEN_ATTEMPTS,
            reason,
        })
    }

    /// Closes every router (bounded by `timeout` each).
    pub(crate) async fn close_all(&mut self, timeout: Duration) {
        for slot in &mut self.slots {
            if let Some(cancel) = slot.enforcer.take() {
                cancel.cancel();
            }
            if let Some(session) = slot.session.take() {
                close(session, timeout).await;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_router_is_unnamed_and_more_are_lettered() {
        assert!(router_names(1).is_empty());
        let names: Vec<String> = router_names(3)
            .iter()
            .map(|n| n.as_str().to_string())
            .collect();
        assert_eq!(names, ["a", "b", "c"]);
        assert_eq!(router_names(28)[27].as_str(), "b1");
    }
}
