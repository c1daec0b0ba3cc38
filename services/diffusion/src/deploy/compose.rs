//! The compose file of a deployment, as text: pure (no file system, no clock), so that the
//! checked-in `docker-compose.yml` is exactly [`compose_file`] of the paper network and a test
//! can say so.
//!
//! One service per router (`router-<name>`, each publishing its own port), per node
//! (`node<k>`), control and the dashboard, plus the one-shot `certs`; an optional `sensor<k>`
//! per sensor node under the profile `sensor`. Every identity has its own volume, mounted by
//! its service only ([`Plan::identities`]); the CA key, the token and the observer stay in
//! `certs`, which only the one-shot mounts.

use std::fmt::Write;

/// What the generator knows of a deployment.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Plan {
    /// The network name (key prefix `diffusion/<network>/`).
    pub network: String,
    /// Its scenario (for the header only).
    pub scenario: String,
    pub nodes: usize,
    /// `(name, port)` of each router, in the network file's order (`a`, `b`, ...).
    pub routers: Vec<(String, u16)>,
    /// Nodes that may take their data from a `sensor<k>` service (profile `sensor`).
    pub sensors: Vec<usize>,
    /// The directory of the network file, relative to the compose file (`config/docker`).
    pub config_dir: String,
}

/// One identity of the plan: its volume and the service that mounts it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PlannedIdentity {
    pub identity: String,
    pub volume: String,
    pub service: String,
}

impl Plan {
    /// Every identity a container of the deployment runs as, with its volume.
    pub fn identities(&self) -> Vec<PlannedIdentity> {
        let one = |identity: String, service: String| PlannedIdentity {
            volume: format!("certs-{identity}"),
            identity,
            service,
        };
        let mut out: Vec<PlannedIdentity> = self
            .routers
            .iter()
            .map(|(name, _)| one(format!("router-{name}"), format!("router-{name}")))
            .collect();
        out.push(one("control".into(), "control".into()));
        out.push(one("dashboard".into(), "dashboard".into()));
        out.extend((1..=self.nodes).map(|k| one(format!("node-{k}"), format!("node{k}"))));
        out.extend(
            self.sensors
                .iter()
                .map(|k| one(format!("sensor-{k}"), format!("sensor{k}"))),
        );
        out
    }

    /// The environment variable of router `i`'s published port: `ZENOH_PORT` for the first,
    /// `ZENOH_PORT_<NAME>` for the others (`ZENOH_PORT_B`).
    fn port_variable(&self, i: usize) -> String {
        match i {
            0 => "ZENOH_PORT".into(),
            _ => format!("ZENOH_PORT_{}", self.routers[i].0.to_ascii_uppercase()),
        }
    }
}

/// `n` routers as words: "one zenoh router", "two zenoh routers", "12 zenoh routers".
fn routers_in_words(n: usize) -> String {
    let words = [
        "no", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine",
    ];
    let count = words
        .get(n)
        .map_or_else(|| n.to_string(), |w| w.to_string());
    format!("{count} zenoh router{}", if n == 1 { "" } else { "s" })
}

/// The compose file of `plan`.
pub fn compose_file(plan: &Plan) -> String {
    let mut out = String::new();
    header(&mut out, plan);
    anchors(&mut out, plan);
    out.push_str("services:\n");
    certs_service(&mut out, plan);
    routers(&mut out, plan);
    control_and_dashboard(&mut out, plan);
    for k in 1..=plan.nodes {
        node(&mut out, plan, k);
    }
    for &k in &plan.sensors {
        sensor(&mut out, plan, k);
    }
    volumes(&mut out, plan);
    out
}

/// `text` as `#` comment lines of at most 96 characters, words kept whole.
fn comment(out: &mut String, text: &str) {
    let mut line = String::from("#");
    for word in text.split_whitespace() {
        if line.len() + 1 + word.len() > 96 && line.len() > 1 {
            out.push_str(&line);
            out.push('\n');
            line = String::from("#");
        }
        line.push(' ');
        line.push_str(word);
    }
    out.push_str(&line);
    out.push('\n');
}

fn header(out: &mut String, plan: &Plan) {
    let n = plan.nodes;
    let r = plan.routers.len();
    let names: Vec<String> = plan
        .routers
        .iter()
        .map(|(name, _)| format!("`router-{name}`"))
        .collect();
    let ports: Vec<String> = (0..r)
        .map(|i| format!("{} (router-{}),", plan.port_variable(i), plan.routers[i].0))
        .collect();
    let c = &plan.config_dir;
    comment(
        out,
        &format!(
            "diffusion-net on a LAN: network `{}` ({}), {n} nodes, the control API and {}, one \
             container each, and the rerun dashboard (a web viewer served on WEB_PORT), from one \
             build (the command picks the service; the dashboard's image has rerun, the others a \
             slim binary). Secured by default. Written by `diffusion deploy compose` \
             (docs/deployment.md, \"Generate a deployment\"): regenerate it rather than edit it.",
            plan.network,
            plan.scenario,
            routers_in_words(r),
        ),
    );
    out.push_str(
        "#
#   docker compose up -d          # builds the image from source the first time (Dockerfile)
#   docker compose cp certs:/certs/token ./token          # the API's bearer token
#   docker compose cp certs:/certs/observer ./observer    # a read-only zenoh identity
#   curl --cacert observer/ca.pem -H \"Authorization: Bearer $(cat token)\" \\
#        https://127.0.0.1:8080/v1/network
#   docker compose down           # `down -v` also deletes the certificates
",
    );
    for &k in &plan.sensors {
        let _ = writeln!(
            out,
            "#   NODE{k}_CONFIG=sensor.toml docker compose --profile sensor up -d    # node {k} fed by a sensor"
        );
    }
    out.push_str(
        "#   IDENTITIES=$PWD/ids docker compose -f docker-compose.yml -f docker-compose.offline-ca.yml up -d
#                                 # identities issued elsewhere: no CA key on this host
#
",
    );
    comment(
        out,
        "Security (docs/deployment.md): the one-shot `certs` service fills the certificate \
         volumes once (`diffusion certs --if-empty`): a CA, one certificate per identity, the API \
         token. Each service mounts only its own identity's volume (`certs-node-1` holds node-1's \
         key and nobody else's); the CA key, the token and the observer identity stay in `certs`, \
         which only the one-shot mounts. Each router listens on TLS only, requires a client \
         certificate of the CA and enforces the ACL generated from the network file (node k puts \
         only on node/k/...; only control puts the config). The API speaks HTTPS and requires the \
         token for mutations.",
    );
    out.push_str("#\n");
    comment(
        out,
        &format!(
            "How they find each other: every service is a zenoh client of every router (the \
             network file's [routers]: {}), linked to one and failing over to another; nothing \
             relies on multicast. To spread them over several hosts, name each router's host in \
             [routers] and generate the certificates with `--san <host>` (docs/deployment.md, \
             \"Several hosts\"). Configuration: the network file ({c}/network.toml, mounted \
             read-only at /etc/diffusion) and the environment (RUST_LOG, the published ports \
             API_PORT, {} WEB_PORT and GRPC_PORT and the addresses they bind, DIFFUSION_IMAGE, \
             DIFFUSION_SERVICE_IMAGE).",
            names.join(", "),
            ports.join(" "),
        ),
    );
    out.push_str("#\n# The image has no shell: health checks run `diffusion probe`.\n\n");
}

fn anchors(out: &mut String, plan: &Plan) {
    out.push_str(
        "# two images from one build (Dockerfile): the full `diffusion` binary for the dashboard (it
# links rerun and its web viewer), and the slim `diffusion-service` binary (installed as
# /usr/local/bin/diffusion, the same commands) for everything else
x-diffusion: &diffusion
  image: ${DIFFUSION_IMAGE:-diffusion-net:latest}
  build: .
  restart: unless-stopped
  stop_grace_period: 15s
  environment:
    RUST_LOG: ${RUST_LOG:-info}

x-service: &service
  <<: *diffusion
  image: ${DIFFUSION_SERVICE_IMAGE:-diffusion-net-service:latest}
  build:
    context: .
    target: service

# every service but `certs` waits for the certificates
x-certs-done: &certs-done
  certs:
    condition: service_completed_successfully

# the clients wait for every router at `up`; afterwards they ride out any one's absence
x-routers-up: &routers-up
  <<: *certs-done
",
    );
    for (name, _) in &plan.routers {
        let _ = write!(out, "  router-{name}:\n    condition: service_healthy\n");
    }
    out.push_str(
        "
x-node: &node
  <<: *service
  depends_on: *routers-up
  healthcheck:
    # in-process state of the node (plain HTTP inside the container, not published)
    test: [\"CMD\", \"/usr/local/bin/diffusion\", \"probe\", \"http://127.0.0.1:9000/healthz\"]
    interval: 5s
    timeout: 4s
    retries: 6
    start_period: 30s

",
    );
}

fn certs_service(out: &mut String, plan: &Plan) {
    let c = &plan.config_dir;
    let sensors: Vec<String> = plan.sensors.iter().map(usize::to_string).collect();
    out.push_str(
        "  certs:
    <<: *service
    # one-shot: fills the volumes the first time, then exits 0 without writing (--if-empty)
    restart: \"no\"
",
    );
    if sensors.is_empty() {
        out.push_str(
            "    command: [\"certs\", \"--config\", \"/etc/diffusion/network.toml\", \"--out\", \"/certs\", \"--if-empty\"]\n",
        );
    } else {
        let _ = write!(
            out,
            "    # (--sensors {s}: the sensors' identities too, for the optional `sensor` services)
    command: [\"certs\", \"--config\", \"/etc/diffusion/network.toml\", \"--out\", \"/certs\", \"--if-empty\",
              \"--sensors\", \"{s}\"]
",
            s = sensors.join(",")
        );
    }
    let _ = write!(
        out,
        "    volumes:
      - ./{c}:/etc/diffusion:ro
      - certs:/certs
"
    );
    for id in plan.identities() {
        let _ = writeln!(out, "      - {}:/certs/{}", id.volume, id.identity);
    }
    out.push('\n');
}

fn routers(out: &mut String, plan: &Plan) {
    let c = &plan.config_dir;
    let _ = write!(
        out,
        "  # {routers} in a mesh (the network file's [routers]): each enforces the ACL on its own
  # clients' links and links to the others over mutual TLS; every client lists them all and
  # fails over when it loses its router. Spread them over hosts on a LAN (docs/deployment.md).
",
        routers = routers_in_words(plan.routers.len())
    );
    for (i, (name, port)) in plan.routers.iter().enumerate() {
        let host_port = 7447 + i;
        let var = plan.port_variable(i);
        let _ = write!(
            out,
            "  router-{name}:
    <<: *service
    command: [\"router\", \"--config\", \"/etc/diffusion/network.toml\", \"--name\", \"{name}\"]
    volumes:
      - ./{c}:/etc/diffusion:ro
      - certs-router-{name}:/certs/router-{name}:ro
    depends_on:
      <<: *certs-done
    ports:
      - \"${{ZENOH_BIND:-127.0.0.1}}:${{{var}:-{host_port}}}:{port}\"
    healthcheck:
      test: [\"CMD\", \"/usr/local/bin/diffusion\", \"probe\", \"tcp/127.0.0.1:{port}\"]
      interval: 2s
      timeout: 2s
      retries: 15

"
        );
    }
}

fn control_and_dashboard(out: &mut String, plan: &Plan) {
    let c = &plan.config_dir;
    let _ = write!(
        out,
        "  control:
    <<: *service
    # HTTPS with the control certificate; mutations need the token (/certs/control/token)
    command: [\"control\", \"--config\", \"/etc/diffusion/network.toml\"]
    volumes:
      - ./{c}:/etc/diffusion:ro
      - certs-control:/certs/control:ro
      # the version the network runs ([control] state_file): a restart comes back to it
      - control-state:/var/lib/diffusion
    ports:
      - \"${{API_BIND:-127.0.0.1}}:${{API_PORT:-8080}}:8080\"
    depends_on: *routers-up
    healthcheck:
      test: [\"CMD\", \"/usr/local/bin/diffusion\", \"probe\", \"https://127.0.0.1:8080/healthz\",
             \"--ca\", \"/certs/control/ca.pem\"]
      interval: 5s
      timeout: 4s
      retries: 6

  dashboard:
    <<: *diffusion
    # the viewer's URL names the gRPC port, so it is the same inside and outside
    command: [\"dashboard\", \"--config\", \"/etc/diffusion/network.toml\", \"--serve\",
              \"--web-port\", \"${{WEB_PORT:-9090}}\", \"--grpc-port\", \"${{GRPC_PORT:-9876}}\",
              \"--viewer-bind\", \"0.0.0.0\"]
    volumes:
      - ./{c}:/etc/diffusion:ro
      - certs-dashboard:/certs/dashboard:ro
    ports:
      - \"${{VIEWER_BIND:-127.0.0.1}}:${{WEB_PORT:-9090}}:${{WEB_PORT:-9090}}\"
      - \"${{VIEWER_BIND:-127.0.0.1}}:${{GRPC_PORT:-9876}}:${{GRPC_PORT:-9876}}\"
    depends_on: *routers-up
    healthcheck:
      test: [\"CMD\", \"/usr/local/bin/diffusion\", \"probe\", \"http://127.0.0.1:${{WEB_PORT:-9090}}/\"]
      interval: 5s
      timeout: 4s
      retries: 6
      start_period: 20s

"
    );
}

fn node(out: &mut String, plan: &Plan, k: usize) {
    let c = &plan.config_dir;
    if plan.sensors.contains(&k) {
        let _ = write!(
            out,
            "  node{k}:
    <<: *node
    # NODE{k}_CONFIG=sensor.toml (with the `sensor` profile): node {k} iterates on sensor-{k}'s samples
    command: [\"node\", \"--config\", \"/etc/diffusion/${{NODE{k}_CONFIG:-network.toml}}\", \"--id\", \"{k}\",
              \"--health\", \"0.0.0.0:9000\"]
"
        );
    } else {
        let _ = write!(
            out,
            "  node{k}:
    <<: *node
    command: [\"node\", \"--config\", \"/etc/diffusion/network.toml\", \"--id\", \"{k}\", \"--health\", \"0.0.0.0:9000\"]
"
        );
    }
    let _ = write!(
        out,
        "    volumes:
      - ./{c}:/etc/diffusion:ro
      - certs-node-{k}:/certs/node-{k}:ro

"
    );
}

fn sensor(out: &mut String, plan: &Plan, k: usize) {
    let c = &plan.config_dir;
    let _ = write!(
        out,
        "  # optional (profile `sensor`): an external sensor replaying observations into node {k}
  # (diffusion feed, as sensor-{k}: its certificate may only put on node/{k}/samples); run node {k}
  # with NODE{k}_CONFIG=sensor.toml so that it takes them. SENSOR_DATA: a directory holding
  # node-{k}.csv (rows u1..um,d; default {c}/sensor).
  sensor{k}:
    <<: *service
    profiles: [\"sensor\"]
    command: [\"feed\", \"--config\", \"/etc/diffusion/${{NODE{k}_CONFIG:-network.toml}}\", \"--node\", \"{k}\",
              \"--csv\", \"/data/node-{k}.csv\", \"--loop\"]
    volumes:
      - ./{c}:/etc/diffusion:ro
      - ${{SENSOR_DATA:-./{c}/sensor}}:/data:ro
      - certs-sensor-{k}:/certs/sensor-{k}:ro
    depends_on: *routers-up

"
    );
}

fn volumes(out: &mut String, plan: &Plan) {
    out.push_str(
        "# control-state: the control service's configuration; the certificates: `certs` (CA key,
# token, observer) is mounted by the one-shot only, `certs-<identity>` by its service only
volumes:
  control-state:
  certs:
",
    );
    for id in plan.identities() {
        let _ = writeln!(out, "  {}:", id.volume);
    }
}

/// The identity plan as Markdown: which volume holds which identity, mounted by which service.
pub fn identity_plan(plan: &Plan) -> String {
    let mut out = format!(
        "# Identities of network `{}`\n\nWritten by `diffusion deploy compose` with the compose file. The one-shot `certs` service\nfills each volume once; each service mounts its own only. `certs` holds the CA (`ca.pem`,\n`ca.key`), the API token and the `observer` identity, and only the one-shot mounts it: keep the\nCA elsewhere with `docker-compose.offline-ca.yml` (docs/deployment.md).\n\n| identity | volume | mounted by |\n|---|---|---|\n",
        plan.network
    );
    for id in plan.identities() {
        let _ = writeln!(
            out,
            "| `{}` | `{}` | `{}` |",
            id.identity, id.volume, id.service
        );
    }
    out.push_str("| the CA, the token, `observer` | `certs` | `certs` (the one-shot) |\n");
    out
}

/// The override of the compose file for identities issued elsewhere: each identity's
/// directory under `${IDENTITIES}` bind-mounted read-only in place of its volume, and the
/// one-shot listing what it sees instead of generating a CA.
pub fn offline_ca_override(plan: &Plan) -> String {
    let ids = plan.identities();
    let names: Vec<&str> = ids.iter().map(|i| i.identity.as_str()).collect();
    let mut out = format!(
        "# The deployment of docker-compose.yml from identities issued elsewhere (docs/deployment.md,
# \"Compose with identities generated elsewhere\"): no CA key on this host, nor in any volume.
# Written by `diffusion deploy compose` with the compose file.
#
#   diffusion certs init --config {c}/network.toml --out ca        # on the CA machine
#   for id in {list}; do
#     diffusion certs issue --config {c}/network.toml --identity $id --ca-key ca/ca.key --out ids
#   done                                                    # then copy ids/ (never ca/) here
#   IDENTITIES=$PWD/ids docker compose -f docker-compose.yml -f docker-compose.offline-ca.yml up -d
#
# Each identity's directory is bind-mounted read-only in place of its volume; the one-shot
# `certs` service generates nothing and only lists what it sees and when it expires
# (`certs renew --dry-run`, which needs no CA key). The API token is ids/control/token.
services:
  certs:
    command: [\"certs\", \"renew\", \"--dry-run\", \"--out\", \"/certs\", \"--within-days\", \"30\"]
    volumes:
",
        c = plan.config_dir,
        list = names.join(" "),
    );
    for (i, id) in ids.iter().enumerate() {
        let source = if i == 0 {
            "${IDENTITIES:?set IDENTITIES to the directory of the issued identities}"
        } else {
            "${IDENTITIES}"
        };
        let _ = writeln!(out, "      - {source}/{0}:/certs/{0}:ro", id.identity);
    }
    for id in &ids {
        let _ = write!(
            out,
            "  {}:\n    volumes: [\"${{IDENTITIES}}/{1}:/certs/{1}:ro\"]\n",
            id.service, id.identity
        );
    }
    out
}
