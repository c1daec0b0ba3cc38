//! The Docker Swarm stack file of a deployment over several hosts (`diffusion deploy compose
//! --hosts`), as text: pure, like the compose files.
//!
//! Swarm reads a compose file but runs it differently, so the stack is written for it: every
//! service is placed on its host by a constraint on a node label (`diffusion.host.<host> ==
//! true`), its identity comes as swarm secrets (the key, the certificate and the CA, mounted
//! where the service reads them: `/certs/<identity>/`), the network file as a swarm config,
//! and nothing is bind-mounted: the manager sends each secret only to the node that runs its
//! service. The routers are reached by service name on the stack's overlay network, resolved
//! to the task's own address (`endpoint_mode: dnsrr`: no virtual IP, which needs the kernel's
//! IPVS and cuts long-lived idle connections), and publish their ports on their own host only
//! (`mode: host`).
//!
//! Swarm secrets cannot change in place, so each one's name carries the version of what it
//! holds (the certificate's expiry, [`Versions`]): a renewed identity is a new secret, and
//! `docker stack deploy` again restarts only the services whose identity changed.

use std::collections::BTreeMap;
use std::fmt::Write;

use super::compose::Plan;
use super::hosts::Hosts;

/// The version of each identity's files (`node-3` → its certificate's expiry in Unix seconds;
/// `ca` → the CA's): the suffix of its secrets' names.
pub type Versions = BTreeMap<String, u64>;

/// Where the files of the stack are, relative to the stack file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StackFiles {
    /// The network file the services read (routers by service name): `stack/network.toml`.
    pub network: String,
    /// A scenario file beside it, if the scenario is not built in: `(file name, path)`.
    pub scenario: Option<(String, String)>,
}

/// One service of the stack.
struct Service<'a> {
    name: String,
    identity: String,
    /// The full image (the dashboard's) instead of the slim one.
    full: bool,
    command: String,
    /// `(container port, published port expression)`.
    ports: Vec<(String, String)>,
    health: &'a str,
    start_period: Option<&'a str>,
    state_volume: bool,
}

/// The stack file of `plan` over `hosts`.
pub fn stack_file(plan: &Plan, hosts: &Hosts, files: &StackFiles, versions: &Versions) -> String {
    let mut out = String::new();
    header(&mut out, plan, hosts);
    out.push_str(
        "version: \"3.8\"

x-service: &service
  image: ${DIFFUSION_SERVICE_IMAGE:-diffusion-net-service:latest}
  stop_grace_period: 15s
  environment:
    RUST_LOG: ${RUST_LOG:-info}

services:
",
    );
    let node_health =
        "[\"CMD\", \"/usr/local/bin/diffusion\", \"probe\", \"http://127.0.0.1:9000/healthz\"]";
    let mut services = Vec::new();
    let router_health: Vec<String> = plan
        .routers
        .iter()
        .map(|(_, port)| {
            format!("[\"CMD\", \"/usr/local/bin/diffusion\", \"probe\", \"tcp/127.0.0.1:{port}\"]")
        })
        .collect();
    for (i, (name, port)) in plan.routers.iter().enumerate() {
        services.push(Service {
            name: format!("router-{name}"),
            identity: format!("router-{name}"),
            full: false,
            command: format!(
                "[\"router\", \"--config\", \"/etc/diffusion/network.toml\", \"--name\", \"{name}\"]"
            ),
            ports: vec![(
                port.to_string(),
                format!("${{{}:-{port}}}", plan.port_variable(i)),
            )],
            health: &router_health[i],
            start_period: None,
            state_volume: false,
        });
    }
    services.push(Service {
        name: "control".into(),
        identity: "control".into(),
        full: false,
        command: "[\"control\", \"--config\", \"/etc/diffusion/network.toml\"]".into(),
        ports: vec![("8080".into(), "${API_PORT:-8080}".into())],
        health: "[\"CMD\", \"/usr/local/bin/diffusion\", \"probe\", \"https://127.0.0.1:8080/healthz\", \"--ca\", \"/certs/control/ca.pem\"]",
        start_period: None,
        state_volume: true,
    });
    services.push(Service {
        name: "dashboard".into(),
        identity: "dashboard".into(),
        full: true,
        command: "[\"dashboard\", \"--config\", \"/etc/diffusion/network.toml\", \"--serve\", \"--web-port\", \"${WEB_PORT:-9090}\", \"--grpc-port\", \"${GRPC_PORT:-9876}\", \"--viewer-bind\", \"0.0.0.0\"]".into(),
        ports: vec![
            ("${WEB_PORT:-9090}".into(), "${WEB_PORT:-9090}".into()),
            ("${GRPC_PORT:-9876}".into(), "${GRPC_PORT:-9876}".into()),
        ],
        health: "[\"CMD\", \"/usr/local/bin/diffusion\", \"probe\", \"http://127.0.0.1:${WEB_PORT:-9090}/\"]",
        start_period: Some("20s"),
        state_volume: false,
    });
    for k in 1..=plan.nodes {
        services.push(Service {
            name: format!("node{k}"),
            identity: format!("node-{k}"),
            full: false,
            command: format!(
                "[\"node\", \"--config\", \"/etc/diffusion/network.toml\", \"--id\", \"{k}\", \"--health\", \"0.0.0.0:9000\"]"
            ),
            ports: Vec::new(),
            health: node_health,
            start_period: Some("30s"),
            state_volume: false,
        });
    }
    for s in &services {
        service(&mut out, hosts, files, versions, s);
    }
    out.push_str("configs:\n  network:\n");
    let _ = writeln!(out, "    file: ./{}", files.network);
    if let Some((name, path)) = &files.scenario {
        let _ = write!(out, "  scenario:\n    # {name}\n    file: ./{path}\n");
    }
    out.push_str(
        "\n# each identity's files, from the host's bundle (hosts/<host>/identities); the manager sends\n# a secret only to the node that runs a service using it\nsecrets:\n",
    );
    let ca_from = hosts.hosts[0].name.as_str();
    let ca_holder = hosts.identities_on(0).first().copied().unwrap_or("control");
    let _ = write!(
        out,
        "  {}:\n    file: ./hosts/{ca_from}/identities/{ca_holder}/ca.pem\n",
        secret_name("ca", "", versions)
    );
    for s in &services {
        let host = &hosts.host_of(&s.identity).name;
        for file in secret_files(&s.identity) {
            let _ = write!(
                out,
                "  {}:\n    file: ./hosts/{host}/identities/{}/{file}\n",
                secret_name(&s.identity, file, versions),
                s.identity
            );
        }
    }
    out.push_str(
        "\n# control's configuration, on control's host (a local volume of the node it is placed on)\nvolumes:\n  control-state:\n",
    );
    out
}

/// The files of `identity` that are secrets (the CA certificate is one secret of its own).
fn secret_files(identity: &str) -> &'static [&'static str] {
    if identity == "control" {
        &["cert.pem", "key.pem", "token"]
    } else {
        &["cert.pem", "key.pem"]
    }
}

/// `node-3-key-v1767225600`: the secret of `identity`'s `file`, named by its version.
fn secret_name(identity: &str, file: &str, versions: &Versions) -> String {
    let kind = file.trim_end_matches(".pem");
    let version = versions.get(identity).copied().unwrap_or(0);
    if kind.is_empty() {
        format!("{identity}-v{version}")
    } else {
        format!("{identity}-{kind}-v{version}")
    }
}

fn service(out: &mut String, hosts: &Hosts, files: &StackFiles, versions: &Versions, s: &Service) {
    let host = &hosts.host_of(&s.identity).name;
    let id = &s.identity;
    let _ = writeln!(out, "  {}:\n    <<: *service", s.name);
    if s.full {
        out.push_str("    image: ${DIFFUSION_IMAGE:-diffusion-net:latest}\n");
    }
    let _ = write!(
        out,
        "    command: {}\n    configs:\n      - source: network\n        target: /etc/diffusion/network.toml\n",
        s.command
    );
    if let Some((name, _)) = &files.scenario {
        let _ = writeln!(
            out,
            "      - source: scenario\n        target: /etc/diffusion/{name}"
        );
    }
    let _ = write!(
        out,
        "    secrets:\n      - source: {}\n        target: /certs/{id}/ca.pem\n",
        secret_name("ca", "", versions)
    );
    for file in secret_files(id) {
        let _ = write!(
            out,
            "      - source: {}\n        target: /certs/{id}/{file}\n        mode: 0400\n",
            secret_name(id, file, versions)
        );
    }
    if s.state_volume {
        out.push_str("    volumes:\n      - control-state:/var/lib/diffusion\n");
    }
    if !s.ports.is_empty() {
        out.push_str("    ports:\n");
        for (target, published) in &s.ports {
            let _ = write!(
                out,
                "      - target: {target}\n        published: {published}\n        mode: host\n"
            );
        }
    }
    let _ = write!(
        out,
        "    healthcheck:\n      test: {}\n      interval: 5s\n      timeout: 4s\n      retries: 6\n",
        s.health
    );
    if let Some(p) = s.start_period {
        let _ = writeln!(out, "      start_period: {p}");
    }
    let _ = write!(
        out,
        "    deploy:\n      endpoint_mode: dnsrr\n      placement:\n        constraints: [\"node.labels.diffusion.host.{host} == true\"]\n      restart_policy:\n        condition: any\n        delay: 2s\n\n"
    );
}

fn header(out: &mut String, plan: &Plan, hosts: &Hosts) {
    let labels: Vec<String> = hosts
        .hosts
        .iter()
        .map(|h| format!("diffusion.host.{}=true", h.name))
        .collect();
    let _ = write!(
        out,
        "# diffusion-net as a Docker Swarm stack: network `{network}` ({scenario}), {nodes} nodes, {r} routers,
# control and the dashboard over {h} hosts ({names}). Written by `diffusion deploy compose --hosts`
# (docs/deployment.md, \"Docker Swarm\"): regenerate it rather than edit it.
#
#   docker node update --label-add diffusion.host.<host>=true <swarm node>   # once per host:
#                                 # {labels}
#   docker stack deploy --resolve-image never -c stack.yml diffusion        # from this directory
#   docker stack rm diffusion
#
# Every service is placed on its host by a label constraint; its identity comes as swarm secrets
# (key, certificate, CA) mounted at /certs/<identity>/, the network file as a config: nothing is
# bind-mounted, and a node receives only the secrets of the services it runs. The images must be
# on every node (docker load, or DIFFUSION_IMAGE and DIFFUSION_SERVICE_IMAGE naming a registry's).
# Swarm has no start order: the clients retry until their routers answer.

",
        network = plan.network,
        scenario = plan.scenario,
        nodes = plan.nodes,
        r = plan.routers.len(),
        h = hosts.hosts.len(),
        names = hosts
            .hosts
            .iter()
            .map(|h| h.name.as_str())
            .collect::<Vec<_>>()
            .join(", "),
        labels = labels.join(" "),
    );
}
