//! The identities of a network: one certificate (and one ACL subject) each.
//!
//! The common name is what the router's ACL matches on, so it is the single spelling used
//! everywhere: directory names, certificate CNs, ACL subjects, command-line arguments.

use std::fmt;
use std::str::FromStr;

/// A process of a diffusion-net deployment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Identity {
    /// An estimation node, 1-based like the node ids of the network file.
    Node(usize),
    /// The control API (it publishes and serves the configuration).
    Control,
    /// The dashboard (read-only).
    Dashboard,
    /// Any other read-only observer (monitoring, recording).
    Observer,
    /// The zenoh router: it presents the server certificate and enforces the ACL.
    Router,
}

impl Identity {
    /// `node-<k>`, `control`, `dashboard`, `observer` or `router`.
    pub fn common_name(&self) -> String {
        match self {
            Identity::Node(k) => format!("node-{k}"),
            Identity::Control => "control".to_owned(),
            Identity::Dashboard => "dashboard".to_owned(),
            Identity::Observer => "observer".to_owned(),
            Identity::Router => "router".to_owned(),
        }
    }
}

/// Every identity of a network of `nodes` nodes: router, control, dashboard, observer,
/// node-1..=node-N.
pub fn all(nodes: usize) -> Vec<Identity> {
    let mut all = vec![
        Identity::Router,
        Identity::Control,
        Identity::Dashboard,
        Identity::Observer,
    ];
    all.extend((1..=nodes).map(Identity::Node));
    all
}

impl fmt::Display for Identity {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.common_name())
    }
}

/// A string that names no identity.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "unknown identity `{0}`: expected router, control, dashboard, observer or node-<k> (k >= 1)"
)]
pub struct ParseIdentityError(pub String);

impl FromStr for Identity {
    type Err = ParseIdentityError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "control" => Ok(Identity::Control),
            "dashboard" => Ok(Identity::Dashboard),
            "observer" => Ok(Identity::Observer),
            "router" => Ok(Identity::Router),
            _ => s
                .strip_prefix("node-")
                // Only the canonical spelling: `node-03` or `node-+3` would name a certificate
                // whose CN is not the one the ACL expects.
                .filter(|k| !k.is_empty() && k.bytes().all(|b| b.is_ascii_digit()))
                .filter(|k| !k.starts_with('0'))
                .and_then(|k| k.parse::<usize>().ok())
                .map(Identity::Node)
                .ok_or_else(|| ParseIdentityError(s.to_owned())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn common_names_round_trip() {
        for who in all(12) {
            let cn = who.common_name();
            assert_eq!(cn, who.to_string());
            assert_eq!(cn.parse::<Identity>(), Ok(who));
        }
        assert_eq!("node-12".parse(), Ok(Identity::Node(12)));
    }

    #[test]
    fn all_lists_services_then_nodes() {
        let all = all(2);
        assert_eq!(
            all,
            [
                Identity::Router,
                Identity::Control,
                Identity::Dashboard,
                Identity::Observer,
                Identity::Node(1),
                Identity::Node(2)
            ]
        );
    }

    #[test]
    fn rejects_other_names() {
        for bad in [
            "", "node-0", "node-", "node-03", "node-+3", "node--1", "node-x", "Node-1", "ctrl",
            "router ",
        ] {
            assert!(bad.parse::<Identity>().is_err(), "{bad:?} parsed");
        }
        let err = "node-0".parse::<Identity>().map(|_| ()).unwrap_err();
        assert!(err.to_string().contains("`node-0`"), "{err}");
    }
}
