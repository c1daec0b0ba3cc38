//! Configuration versions from the control service. A `NetworkConfig` is checked against this
//! node's graph, then for stability in the mean and the mean square by the same function as a
//! REST change ([`stability::check`]), then added to the core (which refuses a version
//! implausibly far ahead), so that neighbours' updates of that version decode and the ones held
//! for it are applied at once. The node switches to the newest version received at its next
//! iteration boundary ([`Protocol::switch_if_due`]); the shell acknowledges it.

use diffusion_estimator::stability;
use diffusion_proto::WireConfig;

use super::{Notice, Protocol};

/// Configuration messages kept between their arrival and the switch to them.
pub(crate) const RECEIVED_CONFIGS: usize = 4;

/// A switch to a newer configuration, for the shell to act on.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Switch {
    pub version: u64,
    /// The first iteration under it (what the acknowledgement names).
    pub seq: u64,
    /// The `NetworkConfig` bytes as received (served to a control service that lost its
    /// state) and the telemetry rate they give (`None`: the network file's), when kept.
    pub running: Option<(Vec<u8>, Option<f64>)>,
}

impl Protocol {
    /// Takes a `NetworkConfig` message. A version not newer than the one wanted is a no-op; a
    /// refused one is counted and noticed, and nothing changes.
    pub fn on_config(&mut self, bytes: &[u8]) {
        let decoded = WireConfig::decode(bytes).and_then(|c| {
            Ok((
                c.params(&self.scenario.topology)?,
                c.telemetry_hz,
                c.revoked_nodes(),
            ))
        });
        let (params, telemetry_hz, revoked) = match decoded {
            Ok(p) => p,
            Err(e) => {
                self.refuse_config(None, e.to_string());
                return;
            }
        };
        let version = params.version();
        if self.core.knows_version(version) && version <= self.wanted_version {
            return;
        }
        if let Err(e) = stability::check(params.weights(), &self.scenario.data, &params.spec()) {
            self.refuse_config(Some(version), e.to_string());
            return;
        }
        if let Err(e) = self.core.add_config(&params) {
            self.refuse_config(Some(version), e.to_string());
            return;
        }
        self.notices.push(Notice::ConfigReceived {
            version,
            kind: params.kind(),
            mu: params.mu()[self.core.index()],
        });
        // kept (bounded) until the node runs it
        if self.received_configs.len() >= RECEIVED_CONFIGS {
            self.received_configs.pop_front();
        }
        self.received_configs
            .push_back((version, bytes.to_vec(), telemetry_hz));
        if version > self.wanted_version {
            self.wanted_version = version;
            self.wanted_revoked = revoked;
        }
        self.retry_held();
    }

    fn refuse_config(&mut self, version: Option<u64>, error: String) {
        self.counts.bad_configs += 1;
        self.notices.push(Notice::ConfigRefused { version, error });
    }

    /// The newest configuration version received (the one the node switches to next).
    #[cfg(test)]
    pub fn wanted_version(&self) -> u64 {
        self.wanted_version
    }

    /// Switches to the newest configuration received, if it is newer than the one running;
    /// `None` when there is nothing to switch to, or when the core cannot (noticed: the node
    /// goes on under the version it runs).
    pub fn switch_if_due(&mut self) -> Option<Switch> {
        let version = self.wanted_version;
        if version <= self.core.config_version() {
            return None;
        }
        if let Err(e) = self.core.switch_to(version) {
            self.notices.push(Notice::SwitchFailed {
                version,
                error: e.to_string(),
            });
            self.wanted_version = self.core.config_version();
            return None;
        }
        let seq = self.core.iteration() + 1;
        let running = self
            .received_configs
            .iter()
            .position(|(v, _, _)| *v == version)
            .and_then(|at| self.received_configs.remove(at))
            .map(|(_, bytes, hz)| (bytes, hz));
        if running.is_some() {
            self.received_configs.retain(|(v, _, _)| *v > version);
        }
        self.notices.push(Notice::Switched {
            version,
            seq,
            kind: self.core.kind(),
        });
        let revoked = std::mem::take(&mut self.wanted_revoked);
        self.set_revoked(version, revoked);
        Some(Switch {
            version,
            seq,
            running,
        })
    }

    /// Runs under the revoked set of configuration `version` (0-based nodes, increasing): a
    /// neighbour revoked now stops counting at once and what is held of it is dropped; one
    /// taken back is reset like a restarted neighbour, and counts again once it sends.
    fn set_revoked(&mut self, version: u64, revoked: Vec<usize>) {
        let me = self.core.index();
        if revoked.binary_search(&me).is_ok() && self.revoked.binary_search(&me).is_err() {
            self.notices.push(Notice::SelfRevoked { version });
        }
        for slot in 0..self.peers.len() {
            let k = self.peers[slot].k;
            let now = revoked.binary_search(&k).is_ok();
            if now == self.is_revoked(k) {
                continue;
            }
            self.notices.push(Notice::Revoked {
                k,
                version,
                revoked: now,
            });
            let peer = &mut self.peers[slot];
            peer.pending.clear();
            peer.early.clear();
            if now {
                if self.core.is_live(k) {
                    self.core.set_live(k, false);
                    self.notices.push(Notice::Live { k, live: false });
                }
            } else {
                self.core.rejoin(k);
                peer.joining = true;
            }
        }
        self.revoked = revoked;
    }
}
