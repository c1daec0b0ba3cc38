//! The key expressions of one network (docs/contract.md, "Key expressions"), in one place so that nodes, the harness,
//! the dashboard and outside clients agree on them. Node ids `k` are 1-based.

/// The key expressions under `diffusion/<network>/`.
#[derive(Debug, Clone)]
pub struct Keys {
    prefix: String,
}

impl Keys {
    pub fn new(network: &str) -> Self {
        Self {
            prefix: format!("diffusion/{network}"),
        }
    }
    /// `diffusion/<network>`.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }
    /// Compressed updates of node `k`.
    pub fn update(&self, k: usize) -> String {
        format!("{}/node/{k}/update", self.prefix)
    }
    /// Queryable: node `k`'s replica snapshots, for resync.
    pub fn state(&self, k: usize) -> String {
        format!("{}/node/{k}/state", self.prefix)
    }
    /// Telemetry of node `k`.
    pub fn telemetry(&self, k: usize) -> String {
        format!("{}/node/{k}/telemetry", self.prefix)
    }
    /// Every node's telemetry.
    pub fn all_telemetry(&self) -> String {
        format!("{}/node/*/telemetry", self.prefix)
    }
    /// Observations fed to node `k` by an external process.
    pub fn samples(&self, k: usize) -> String {
        format!("{}/node/{k}/samples", self.prefix)
    }
    /// The versioned network configuration (published by the control service; also its
    /// queryable, for late joiners).
    pub fn config(&self) -> String {
        format!("{}/config", self.prefix)
    }
    /// Node `k`'s acknowledgements of configuration versions.
    /// Node `k`'s queryable of the configuration it runs (its `NetworkConfig` bytes), so that
    /// a control service that lost its state can adopt what the network runs.
    pub fn node_config(&self, k: usize) -> String {
        format!("{}/node/{k}/config", self.prefix)
    }

    pub fn ack(&self, k: usize) -> String {
        format!("{}/node/{k}/ack", self.prefix)
    }
    /// Every node's acknowledgements.
    pub fn all_acks(&self) -> String {
        format!("{}/node/*/ack", self.prefix)
    }
    /// The node id of a per-node key (`.../node/<k>/...`).
    pub fn node_id(&self, key: &str) -> Option<usize> {
        key.strip_prefix(&self.prefix)?
            .strip_prefix("/node/")?
            .split('/')
            .next()?
            .parse()
            .ok()
    }
    /// Liveliness token of node `k`.
    pub fn alive(&self, k: usize) -> String {
        format!("{}/alive/{k}", self.prefix)
    }
    /// Every node's liveliness token.
    pub fn all_alive(&self) -> String {
        format!("{}/alive/*", self.prefix)
    }
    /// The node id of a liveliness key (`.../alive/<k>`).
    pub fn alive_id(&self, key: &str) -> Option<usize> {
        key.strip_prefix(&self.prefix)?
            .strip_prefix("/alive/")?
            .parse()
            .ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_follow_the_contract() {
        let keys = Keys::new("paper");
        assert_eq!(keys.update(3), "diffusion/paper/node/3/update");
        assert_eq!(keys.state(3), "diffusion/paper/node/3/state");
        assert_eq!(keys.telemetry(3), "diffusion/paper/node/3/telemetry");
        assert_eq!(keys.samples(3), "diffusion/paper/node/3/samples");
        assert_eq!(keys.alive(3), "diffusion/paper/alive/3");
        assert_eq!(keys.alive_id("diffusion/paper/alive/12"), Some(12));
        assert_eq!(keys.alive_id("diffusion/other/alive/12"), None);
        assert_eq!(keys.alive_id("diffusion/paper/alive/x"), None);
        assert_eq!(keys.config(), "diffusion/paper/config");
        assert_eq!(keys.ack(2), "diffusion/paper/node/2/ack");
        assert_eq!(keys.node_id("diffusion/paper/node/12/telemetry"), Some(12));
        assert_eq!(keys.node_id("diffusion/paper/config"), None);
    }
}
