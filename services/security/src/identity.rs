//! The identities of a network: one certificate (and one ACL subject) each.
//!
//! The common name is what the router's ACL matches on, so it is the single spelling used
//! everywhere: directory names, certificate CNs, ACL subjects, command-line arguments.
//!
//! Sensors (`sensor-<k>`, an external data source of node `k`) are identities of every network
//! the ACL knows, but [`all`] leaves them out: most deployments have none, and a certificate
//! nobody runs is one more key to keep. They are issued on demand ([`Identity::belongs_to`]
//! says which a network allows).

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
    /// A zenoh router: it presents the server certificate and enforces the ACL on its own
    /// clients' links. A deployment of several names each (`router-a`, `router-b`); one that
    /// names none has the one `router`.
    Router(RouterName),
    /// An external data source of node `k` (1-based): it may only put observations on
    /// `node/<k>/samples` (`diffusion feed`).
    Sensor(usize),
}

/// The name of one router of a deployment: `a` in `router-a`; [`RouterName::UNNAMED`] is the
/// one router of a deployment that names none (common name `router`). 1 to
/// [`RouterName::MAX_LEN`] lower-case letters, digits and inner `-`, so that `router-<name>` is
/// a host name, a directory name and an ACL subject at once. `Copy`, like the identities.
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub struct RouterName {
    len: u8,
    bytes: [u8; RouterName::MAX_LEN],
}

impl RouterName {
    /// The longest name.
    pub const MAX_LEN: usize = 24;
    /// The one router of a deployment that names none.
    pub const UNNAMED: RouterName = RouterName {
        len: 0,
        bytes: [0; RouterName::MAX_LEN],
    };

    /// `name`, when it is a valid router name.
    pub fn new(name: &str) -> Result<Self, ParseIdentityError> {
        let b = name.as_bytes();
        let valid = !b.is_empty()
            && b.len() <= Self::MAX_LEN
            && b.iter()
                .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || *c == b'-')
            && !name.starts_with('-')
            && !name.ends_with('-');
        if !valid {
            return Err(ParseIdentityError(format!("router-{name}")));
        }
        let mut bytes = [0; Self::MAX_LEN];
        bytes[..b.len()].copy_from_slice(b);
        Ok(Self {
            len: b.len() as u8,
            bytes,
        })
    }

    /// The name (empty for [`RouterName::UNNAMED`]).
    pub fn as_str(&self) -> &str {
        // only ASCII was ever copied in
        std::str::from_utf8(&self.bytes[..usize::from(self.len)]).unwrap_or("")
    }

    pub fn is_unnamed(&self) -> bool {
        self.len == 0
    }
}

impl fmt::Debug for RouterName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "RouterName({:?})", self.as_str())
    }
}

impl Identity {
    /// The one router of a deployment that names none.
    pub const ROUTER: Identity = Identity::Router(RouterName::UNNAMED);

    /// `node-<k>`, `control`, `dashboard`, `observer`, `router`, `router-<name>` or
    /// `sensor-<k>`.
    pub fn common_name(&self) -> String {
        match self {
            Identity::Node(k) => format!("node-{k}"),
            Identity::Sensor(k) => format!("sensor-{k}"),
            Identity::Control => "control".to_owned(),
            Identity::Dashboard => "dashboard".to_owned(),
            Identity::Observer => "observer".to_owned(),
            Identity::Router(name) if name.is_unnamed() => "router".to_owned(),
            Identity::Router(name) => format!("router-{}", name.as_str()),
        }
    }

    /// Whether it is a router (of any name).
    pub fn is_router(&self) -> bool {
        matches!(self, Identity::Router(_))
    }

    /// Whether a network of `nodes` nodes and the routers `routers` (the one unnamed `router`
    /// when empty) has this identity: [`all`] and the sensors `sensor-1..=sensor-N`.
    pub fn belongs_to(&self, nodes: usize, routers: &[RouterName]) -> bool {
        match self {
            Identity::Node(k) | Identity::Sensor(k) => (1..=nodes).contains(k),
            Identity::Control | Identity::Dashboard | Identity::Observer => true,
            Identity::Router(name) if routers.is_empty() => name.is_unnamed(),
            Identity::Router(name) => routers.contains(name),
        }
    }
}

/// Every identity of a network of `nodes` nodes and the routers `routers` (the one unnamed
/// `router` when empty): the routers, control, dashboard, observer, node-1..=node-N.
pub fn all(nodes: usize, routers: &[RouterName]) -> Vec<Identity> {
    let mut all: Vec<Identity> = if routers.is_empty() {
        vec![Identity::ROUTER]
    } else {
        routers.iter().copied().map(Identity::Router).collect()
    };
    all.extend([Identity::Control, Identity::Dashboard, Identity::Observer]);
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
    "unknown identity `{0}`: expected router, router-<name> (lower-case letters, digits, inner -; at most 24), control, dashboard, observer, node-<k> or sensor-<k> (k >= 1)"
)]
pub struct ParseIdentityError(pub String);

impl FromStr for Identity {
    type Err = ParseIdentityError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "control" => Ok(Identity::Control),
            "dashboard" => Ok(Identity::Dashboard),
            "observer" => Ok(Identity::Observer),
            "router" => Ok(Identity::ROUTER),
            _ if s.starts_with("router-") => RouterName::new(&s["router-".len()..])
                .map(Identity::Router)
                .map_err(|_| ParseIdentityError(s.to_owned())),
            _ => {
                let (k, make): (_, fn(usize) -> Identity) = match s.strip_prefix("node-") {
                    Some(k) => (Some(k), Identity::Node),
                    None => (s.strip_prefix("sensor-"), Identity::Sensor),
                };
                // Only the canonical spelling: `node-03` or `node-+3` would name a certificate
                // whose CN is not the one the ACL expects.
                k.filter(|k| !k.is_empty() && k.bytes().all(|b| b.is_ascii_digit()))
                    .filter(|k| !k.starts_with('0'))
                    .and_then(|k| k.parse::<usize>().ok())
                    .map(make)
                    .ok_or_else(|| ParseIdentityError(s.to_owned()))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn common_names_round_trip() {
        let routers = [
            RouterName::new("a").unwrap(),
            RouterName::new("host-2").unwrap(),
        ];
        let sensors = [Identity::Sensor(1), Identity::Sensor(12)];
        for who in all(12, &[])
            .into_iter()
            .chain(all(3, &routers))
            .chain(sensors)
        {
            let cn = who.common_name();
            assert_eq!(cn, who.to_string());
            assert_eq!(cn.parse::<Identity>(), Ok(who));
        }
        assert_eq!("node-12".parse(), Ok(Identity::Node(12)));
        assert_eq!("sensor-7".parse(), Ok(Identity::Sensor(7)));
        assert_eq!(Identity::Sensor(7).common_name(), "sensor-7");
    }

    #[test]
    fn all_leaves_sensors_out_and_belongs_to_knows_them() {
        assert!(
            all(5, &[])
                .iter()
                .all(|who| !matches!(who, Identity::Sensor(_)))
        );
        let (a, b) = (RouterName::new("a").unwrap(), RouterName::new("b").unwrap());
        for who in all(5, &[]).into_iter().chain(all(5, &[a, b])) {
            let routers: &[RouterName] = if who == Identity::ROUTER {
                &[]
            } else {
                &[a, b]
            };
            assert!(who.belongs_to(5, routers), "{who}");
        }
        for k in 1..=5 {
            assert!(Identity::Sensor(k).belongs_to(5, &[]));
            assert!(Identity::Node(k).belongs_to(5, &[a]));
        }
        for (who, routers) in [
            (Identity::Sensor(6), &[][..]),
            (Identity::Node(6), &[][..]),
            (Identity::Sensor(0), &[][..]),
            (Identity::ROUTER, &[a, b][..]),
            (Identity::Router(a), &[][..]),
            (Identity::Router(RouterName::new("c").unwrap()), &[a, b][..]),
        ] {
            assert!(!who.belongs_to(5, routers), "{who} in {routers:?}");
        }
    }

    #[test]
    fn all_lists_services_then_nodes() {
        let named = all(
            1,
            &[RouterName::new("a").unwrap(), RouterName::new("b").unwrap()],
        );
        let names: Vec<String> = named.iter().map(Identity::common_name).collect();
        assert_eq!(
            names,
            [
                "router-a",
                "router-b",
                "control",
                "dashboard",
                "observer",
                "node-1"
            ]
        );
        let all = all(2, &[]);
        assert_eq!(
            all,
            [
                Identity::ROUTER,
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
            "",
            "node-0",
            "node-",
            "node-03",
            "node-+3",
            "node--1",
            "node-x",
            "Node-1",
            "sensor-0",
            "sensor-",
            "sensor-07",
            "sensor--1",
            "sensor",
            "sensors-1",
            "ctrl",
            "router ",
            "router-",
            "router-A",
            "router--a",
            "router-a-",
            "router-a.b",
            "router-abcdefghijklmnopqrstuvwxy",
        ] {
            assert!(bad.parse::<Identity>().is_err(), "{bad:?} parsed");
        }
        let err = "node-0".parse::<Identity>().map(|_| ()).unwrap_err();
        assert!(err.to_string().contains("`node-0`"), "{err}");
    }
}
