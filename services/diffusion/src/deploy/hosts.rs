//! Which host runs which service of a deployment spread over several hosts (`diffusion deploy
//! compose --hosts`): pure, so the placement a test checks is the placement written.
//!
//! By default the routers go round-robin over the hosts (router `i` on host `i mod H`), node
//! `k` on host `(k-1) mod H` (with as many hosts as routers, the host of the router it links
//! to first), a sensor with its node, control and the dashboard on the first host; `--place
//! identity=host` moves one. A host that ends up running nothing is refused: it would be
//! given a compose file with no service.

use std::collections::BTreeMap;

use super::compose::Plan;
use crate::UsageError;

/// A host of the deployment: its name (a directory, a compose project, a swarm label) and the
/// address the others reach its routers and control at (a DNS name or an IP address).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Host {
    pub name: String,
    pub address: String,
}

/// The hosts and the host of every identity of a [`Plan`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Hosts {
    pub hosts: Vec<Host>,
    /// Host index of each identity (`node-3`, `router-a`, `control`, ...).
    placed: BTreeMap<String, usize>,
}

/// The largest host count (one compose file each).
pub const MAX_HOSTS: usize = 1024;

impl Host {
    /// `name` or `name=address` (`--hosts`).
    fn parse(spec: &str) -> Result<Host, UsageError> {
        let (name, address) = match spec.split_once('=') {
            Some((n, a)) => (n.trim(), a.trim()),
            None => (spec.trim(), spec.trim()),
        };
        let name_ok = name.len() <= 63
            && name.starts_with(|c: char| c.is_ascii_alphanumeric())
            && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-');
        if !name_ok {
            return Err(UsageError(format!(
                "--hosts {spec:?}: a host name is letters, digits and '-' (at most 63), \
                 optionally `=address`"
            )));
        }
        let address_ok = !address.is_empty()
            && address.len() <= 253
            && address
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '.' | ':'));
        if !address_ok {
            return Err(UsageError(format!(
                "--hosts {spec:?}: the address is a DNS name or an IP address"
            )));
        }
        Ok(Host {
            name: name.to_string(),
            address: address.to_string(),
        })
    }

    /// The zenoh endpoint of a router of this host listening on `port`.
    pub fn endpoint(&self, port: u16) -> String {
        if self.address.contains(':') {
            format!("tls/[{}]:{port}", self.address)
        } else {
            format!("tls/{}:{port}", self.address)
        }
    }
}

impl Hosts {
    /// The hosts of `specs` (`name[=address]` each) and the identities of `plan` placed on
    /// them, the defaults moved by `places` (`identity=host` each).
    pub fn place(plan: &Plan, specs: &[String], places: &[String]) -> Result<Hosts, UsageError> {
        let hosts = specs
            .iter()
            .map(|s| Host::parse(s))
            .collect::<Result<Vec<_>, _>>()?;
        if hosts.is_empty() || hosts.len() > MAX_HOSTS {
            return Err(UsageError(format!("--hosts: 1..={MAX_HOSTS} hosts")));
        }
        for (i, h) in hosts.iter().enumerate() {
            if hosts[..i].iter().any(|o| o.name == h.name) {
                return Err(UsageError(format!("--hosts: {} named twice", h.name)));
            }
        }
        let h = hosts.len();
        let mut placed = BTreeMap::new();
        for (i, (name, _)) in plan.routers.iter().enumerate() {
            placed.insert(format!("router-{name}"), i % h);
        }
        placed.insert("control".to_string(), 0);
        placed.insert("dashboard".to_string(), 0);
        for k in 1..=plan.nodes {
            placed.insert(format!("node-{k}"), (k - 1) % h);
        }
        // a sensor goes with its node (where --place put it), unless placed itself
        let (sensor_places, other_places): (Vec<&String>, Vec<&String>) = places
            .iter()
            .partition(|p| p.trim_start().starts_with("sensor-"));
        apply(&mut placed, &hosts, &other_places, plan.nodes)?;
        for &k in &plan.sensors {
            let node = placed.get(&format!("node-{k}")).copied().unwrap_or(0);
            placed.insert(format!("sensor-{k}"), node);
        }
        apply(&mut placed, &hosts, &sensor_places, plan.nodes)?;
        let out = Hosts { hosts, placed };
        if let Some(idle) = (0..h).find(|&i| out.identities_on(i).is_empty()) {
            return Err(UsageError(format!(
                "--hosts: {} runs nothing (more hosts than services, or --place moved all \
                 away)",
                out.hosts[idle].name
            )));
        }
        Ok(out)
    }

    /// The host index of `identity` (`node-3`); 0 for one the plan does not have.
    pub fn of(&self, identity: &str) -> usize {
        self.placed.get(identity).copied().unwrap_or(0)
    }

    /// The host of `identity`.
    pub fn host_of(&self, identity: &str) -> &Host {
        &self.hosts[self.of(identity)]
    }

    /// The identities host `h` runs, in the plan's order of names.
    pub fn identities_on(&self, h: usize) -> Vec<&str> {
        self.placed
            .iter()
            .filter(|&(_, &i)| i == h)
            .map(|(who, _)| who.as_str())
            .collect()
    }
}

/// Moves each identity of `places` (`identity=host`) to its host.
fn apply(
    placed: &mut BTreeMap<String, usize>,
    hosts: &[Host],
    places: &[&String],
    nodes: usize,
) -> Result<(), UsageError> {
    for place in places {
        let Some((who, host)) = place.split_once('=') else {
            return Err(UsageError(format!(
                "--place {place:?}: IDENTITY=HOST (node-3=site-b)"
            )));
        };
        let (who, host) = (who.trim(), host.trim());
        let Some(index) = hosts.iter().position(|x| x.name == host) else {
            return Err(UsageError(format!(
                "--place {place:?}: {host} is not one of --hosts"
            )));
        };
        let Some(slot) = placed.get_mut(who) else {
            return Err(UsageError(if who.starts_with("sensor-") {
                format!("--place {place:?}: {who} is not a --sensor of the deployment")
            } else {
                format!(
                    "--place {place:?}: {who} is not an identity of the deployment \
                     (router-<name>, control, dashboard, node-1..=node-{nodes}, or a \
                     --sensor's sensor-<k>)"
                )
            }));
        };
        *slot = index;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(nodes: usize, routers: usize, sensors: Vec<usize>) -> Plan {
        Plan {
            network: "t".into(),
            scenario: "s".into(),
            nodes,
            routers: (0..routers)
                .map(|i| (char::from(b'a' + i as u8).to_string(), 7447 + i as u16))
                .collect(),
            sensors,
            config_dir: "config".into(),
        }
    }

    fn specs(names: &[&str]) -> Vec<String> {
        names.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn spreads_routers_and_nodes_and_keeps_a_sensor_with_its_node() {
        let p = plan(7, 2, vec![4]);
        let h = Hosts::place(&p, &specs(&["alpha=10.0.0.1", "beta"]), &[]).expect("places");
        assert_eq!(h.host_of("router-a").name, "alpha");
        assert_eq!(h.host_of("router-b").name, "beta");
        assert_eq!(h.host_of("router-b").address, "beta");
        assert_eq!(h.host_of("node-1").name, "alpha");
        assert_eq!(h.host_of("node-4").name, "beta");
        assert_eq!(h.host_of("sensor-4").name, "beta");
        assert_eq!(h.host_of("control").name, "alpha");
        let on_beta = h.identities_on(1);
        assert!(on_beta.contains(&"node-2") && !on_beta.contains(&"node-3"));
        assert_eq!(h.hosts[0].endpoint(7447), "tls/10.0.0.1:7447");
    }

    #[test]
    fn place_moves_one_identity() {
        let p = plan(7, 2, vec![4]);
        let places = specs(&["node-3=beta", "control=beta", "sensor-4=alpha"]);
        let h = Hosts::place(&p, &specs(&["alpha", "beta"]), &places).expect("places");
        assert_eq!(h.host_of("node-3").name, "beta");
        assert_eq!(h.host_of("control").name, "beta");
        assert_eq!(h.host_of("sensor-4").name, "alpha");
        assert_eq!(h.host_of("node-4").name, "beta");
    }

    #[test]
    fn refuses_what_it_cannot_place() {
        let p = plan(3, 1, vec![]);
        let place = |hosts: &[&str], places: &[&str]| {
            Hosts::place(&p, &specs(hosts), &specs(places)).map_err(|e| e.0)
        };
        let err = place(&["a", "a"], &[]).expect_err("twice");
        assert!(err.contains("named twice"), "{err}");
        let err = place(&["a", "b"], &["node-9=b"]).expect_err("no node-9");
        assert!(err.contains("not an identity"), "{err}");
        let err = place(&["a", "b"], &["node-1=c"]).expect_err("no host c");
        assert!(err.contains("not one of --hosts"), "{err}");
        let err = place(&["a", "b"], &["sensor-1=b"]).expect_err("no sensor");
        assert!(err.contains("not a --sensor"), "{err}");
        let err = place(&["a", "b", "c", "d", "e"], &[]).expect_err("idle host");
        assert!(err.contains("d runs nothing"), "{err}");
        let err = place(&["a/b"], &[]).expect_err("bad name");
        assert!(err.contains("host name"), "{err}");
        let err = place(&["a=x y"], &[]).expect_err("bad address");
        assert!(err.contains("address"), "{err}");
        assert!(place(&["a=fd00::2"], &[]).is_ok());
        assert_eq!(
            Host::parse("v6=fd00::2").expect("v6").endpoint(7447),
            "tls/[fd00::2]:7447"
        );
    }
}
