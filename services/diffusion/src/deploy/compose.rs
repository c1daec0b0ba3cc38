//! The compose file of a deployment, as text: pure (no file system, no clock), so that the
//! checked-in `docker-compose.yml` is exactly [`compose_file`] of the paper network and a test
//! can say so.
//!
//! One service per router (`router-<name>`, each publishing its own port), per node
//! (`node<k>`), control and the dashboard, plus the one-shot `certs`; an optional `sensor<k>`
//! per sensor node under the profile `sensor`. Every identity has its own volume, mounted by
//! its service only ([`Plan::identities`]); the CA key, the token and the observer stay in
//! `certs`, which only the one-shot mounts.
//!
//! Over several hosts ([`host_compose_file`]), each host's file holds its own services only,
//! with no one-shot: each service bind-mounts its identity from the host's bundle
//! (`./identities/<identity>`, issued beforehand), and the clients wait only for the routers
//! of their own host.

use std::fmt::Write;

use super::hosts::Hosts;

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
    pub(crate) fn port_variable(&self, i: usize) -> String {
        match i {
            0 => "ZENOH_PORT".into(),
            _ => format!("ZENOH_PORT_{}", self.routers[i].0.to_ascii_uppercase()),
        }
    }
}

/// What one compose file runs: the whole deployment on one host (its one-shot `certs` fills
/// a volume per identity), or the services of one host of several (`--hosts`), each
/// identity's directory bind-mounted from the host's bundle (`./identities/<identity>`).
#[derive(Debug, Clone, Copy)]
pub(crate) enum Scope<'a> {
    All,
    Host(&'a Hosts, usize),
}

impl Scope<'_> {
    /// Whether this file runs `identity`'s service.
    fn runs(&self, identity: &str) -> bool {
        match self {
            Scope::All => true,
            Scope::Host(hosts, h) => hosts.of(identity) == *h,
        }
    }

    /// The volume line of `identity`'s certificates.
    fn certs_mount(&self, identity: &str) -> String {
        match self {
            Scope::All => format!("certs-{identity}:/certs/{identity}:ro"),
            Scope::Host(..) => format!("./identities/{identity}:/certs/{identity}:ro"),
        }
    }

    /// The routers this file runs.
    fn routers<'p>(&self, plan: &'p Plan) -> Vec<(usize, &'p (String, u16))> {
        plan.routers
            .iter()
            .enumerate()
            .filter(|(_, (name, _))| self.runs(&format!("router-{name}")))
            .collect()
    }

    /// Whether the clients of this file wait for routers (the file runs one at least).
    fn waits_for_routers(&self, plan: &Plan) -> bool {
        !self.routers(plan).is_empty()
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
    anchors(&mut out, plan, Scope::All);
    out.push_str("services:\n");
    certs_service(&mut out, plan);
    services(&mut out, plan, Scope::All);
    volumes(&mut out, plan, Scope::All);
    out
}

/// The compose file of host `h` of `hosts`: its routers, nodes, sensors, and control or the
/// dashboard when they are there; no one-shot (the identities come issued, in the host's
/// bundle).
pub fn host_compose_file(plan: &Plan, hosts: &Hosts, h: usize) -> String {
    let scope = Scope::Host(hosts, h);
    let mut out = String::new();
    host_header(&mut out, plan, hosts, h);
    anchors(&mut out, plan, scope);
    out.push_str("services:\n");
    services(&mut out, plan, scope);
    volumes(&mut out, plan, scope);
    out
}

/// The services of `scope` but the one-shot.
fn services(out: &mut String, plan: &Plan, scope: Scope<'_>) {
    routers(out, plan, scope);
    if scope.runs("control") {
        control(out, plan, scope);
    }
    if scope.runs("dashboard") {
        dashboard(out, plan, scope);
    }
    for k in 1..=plan.nodes {
        if scope.runs(&format!("node-{k}")) {
            node(out, plan, scope, k);
        }
    }
    for &k in &plan.sensors {
        if scope.runs(&format!("sensor-{k}")) {
            sensor(out, plan, scope, k);
        }
    }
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

fn host_header(out: &mut String, plan: &Plan, hosts: &Hosts, h: usize) {
    let host = &hosts.hosts[h];
    let runs = hosts.identities_on(h);
    comment(
        out,
        &format!(
            "diffusion-net on host `{}` ({}), one of {} hosts of network `{}` ({}, {} nodes, {}): \
             {}. Written by `diffusion deploy compose --hosts` (docs/deployment.md, \"Several \
             hosts\"): regenerate it rather than edit it.",
            host.name,
            host.address,
            hosts.hosts.len(),
            plan.network,
            plan.scenario,
            plan.nodes,
            routers_in_words(plan.routers.len()),
            runs.join(", "),
        ),
    );
    out.push_str(
        "#
#   docker compose up -d          # in this directory, copied to the host (the images loaded there)
#   docker compose down
#
",
    );
    comment(
        out,
        "The identities: ./identities holds this host's services' certificates and keys and no \
         other's, each bind-mounted read-only by its service only; no CA key is here. Renew them \
         where the CA is (`diffusion certs renew --out identities --ca-key ...`) and copy the \
         directory back. Every client lists every router at its host's address (the network \
         file's [routers]) and fails over to another when it loses its own.",
    );
    out.push_str("#\n# The image has no shell: health checks run `diffusion probe`.\n\n");
}

fn anchors(out: &mut String, plan: &Plan, scope: Scope<'_>) {
    let all = matches!(scope, Scope::All);
    out.push_str(
        "# two images from one build (Dockerfile): the full `diffusion` binary for the dashboard (it
# links rerun and its web viewer), and the slim `diffusion-service` binary (installed as
# /usr/local/bin/diffusion, the same commands) for everything else
x-diffusion: &diffusion
  image: ${DIFFUSION_IMAGE:-diffusion-net:latest}
",
    );
    if all {
        out.push_str("  build: .\n");
    }
    out.push_str(
        "  restart: unless-stopped
  stop_grace_period: 15s
  environment:
    RUST_LOG: ${RUST_LOG:-info}

x-service: &service
  <<: *diffusion
  image: ${DIFFUSION_SERVICE_IMAGE:-diffusion-net-service:latest}
",
    );
    if all {
        out.push_str(
            "  build:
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
    } else if scope.waits_for_routers(plan) {
        out.push_str(
            "
# the clients wait for this host's routers at `up`; those of the other hosts, and any one's
# absence afterwards, they ride out (they retry and fail over)
x-routers-up: &routers-up
",
        );
    }
    for (_, (name, _)) in scope.routers(plan) {
        let _ = write!(out, "  router-{name}:\n    condition: service_healthy\n");
    }
    out.push_str("\nx-node: &node\n  <<: *service\n");
    if scope.waits_for_routers(plan) {
        out.push_str("  depends_on: *routers-up\n");
    }
    out.push_str(
        "  healthcheck:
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

fn routers(out: &mut String, plan: &Plan, scope: Scope<'_>) {
    let c = &plan.config_dir;
    let here = scope.routers(plan);
    match scope {
        Scope::All => {
            let _ = write!(
                out,
                "  # {routers} in a mesh (the network file's [routers]): each enforces the ACL on its own
  # clients' links and links to the others over mutual TLS; every client lists them all and
  # fails over when it loses its router. Spread them over hosts on a LAN (docs/deployment.md).
",
                routers = routers_in_words(plan.routers.len())
            );
        }
        Scope::Host(..) if here.is_empty() => {}
        Scope::Host(..) => {
            let _ = write!(
                out,
                "  # {routers} of the mesh of {all} (the network file's [routers]), published on
  # this host's address for the other hosts' services (ZENOH_BIND: the address to bind)
",
                routers = routers_in_words(here.len()),
                all = plan.routers.len(),
            );
        }
    }
    for (i, (name, port)) in here {
        let published = match scope {
            Scope::All => format!(
                "${{ZENOH_BIND:-127.0.0.1}}:${{{}:-{}}}:{port}",
                plan.port_variable(i),
                7447 + i
            ),
            Scope::Host(..) => format!("${{ZENOH_BIND:-0.0.0.0}}:{port}:{port}"),
        };
        let _ = write!(
            out,
            "  router-{name}:
    <<: *service
    command: [\"router\", \"--config\", \"/etc/diffusion/network.toml\", \"--name\", \"{name}\"]
    volumes:
      - ./{c}:/etc/diffusion:ro
      - {mount}
",
            mount = scope.certs_mount(&format!("router-{name}")),
        );
        if matches!(scope, Scope::All) {
            out.push_str("    depends_on:\n      <<: *certs-done\n");
        }
        let _ = write!(
            out,
            "    ports:
      - \"{published}\"
    healthcheck:
      test: [\"CMD\", \"/usr/local/bin/diffusion\", \"probe\", \"tcp/127.0.0.1:{port}\"]
      interval: 2s
      timeout: 2s
      retries: 15

"
        );
    }
}

/// `    depends_on: *routers-up` where the file's clients wait for its routers.
fn depends_on_routers(out: &mut String, plan: &Plan, scope: Scope<'_>) {
    if scope.waits_for_routers(plan) {
        out.push_str("    depends_on: *routers-up\n");
    }
}

fn control(out: &mut String, plan: &Plan, scope: Scope<'_>) {
    let c = &plan.config_dir;
    let _ = write!(
        out,
        "  control:
    <<: *service
    # HTTPS with the control certificate; mutations need the token (/certs/control/token)
    command: [\"control\", \"--config\", \"/etc/diffusion/network.toml\"]
    volumes:
      - ./{c}:/etc/diffusion:ro
      - {mount}
      # the version the network runs ([control] state_file): a restart comes back to it
      - control-state:/var/lib/diffusion
    ports:
      - \"${{API_BIND:-127.0.0.1}}:${{API_PORT:-8080}}:8080\"
",
        mount = scope.certs_mount("control"),
    );
    depends_on_routers(out, plan, scope);
    out.push_str(
        "    healthcheck:
      test: [\"CMD\", \"/usr/local/bin/diffusion\", \"probe\", \"https://127.0.0.1:8080/healthz\",
             \"--ca\", \"/certs/control/ca.pem\"]
      interval: 5s
      timeout: 4s
      retries: 6

",
    );
}

fn dashboard(out: &mut String, plan: &Plan, scope: Scope<'_>) {
    let c = &plan.config_dir;
    let _ = write!(
        out,
        "  dashboard:
    <<: *diffusion
    # the viewer's URL names the gRPC port, so it is the same inside and outside
    command: [\"dashboard\", \"--config\", \"/etc/diffusion/network.toml\", \"--serve\",
              \"--web-port\", \"${{WEB_PORT:-9090}}\", \"--grpc-port\", \"${{GRPC_PORT:-9876}}\",
              \"--viewer-bind\", \"0.0.0.0\"]
    volumes:
      - ./{c}:/etc/diffusion:ro
      - {mount}
    ports:
      - \"${{VIEWER_BIND:-127.0.0.1}}:${{WEB_PORT:-9090}}:${{WEB_PORT:-9090}}\"
      - \"${{VIEWER_BIND:-127.0.0.1}}:${{GRPC_PORT:-9876}}:${{GRPC_PORT:-9876}}\"
",
        mount = scope.certs_mount("dashboard"),
    );
    depends_on_routers(out, plan, scope);
    out.push_str(
        "    healthcheck:
      test: [\"CMD\", \"/usr/local/bin/diffusion\", \"probe\", \"http://127.0.0.1:${WEB_PORT:-9090}/\"]
      interval: 5s
      timeout: 4s
      retries: 6
      start_period: 20s

",
    );
}

fn node(out: &mut String, plan: &Plan, scope: Scope<'_>, k: usize) {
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
      - {mount}

",
        mount = scope.certs_mount(&format!("node-{k}")),
    );
}

fn sensor(out: &mut String, plan: &Plan, scope: Scope<'_>, k: usize) {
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
      - {mount}
",
        mount = scope.certs_mount(&format!("sensor-{k}")),
    );
    depends_on_routers(out, plan, scope);
    out.push('\n');
}

fn volumes(out: &mut String, plan: &Plan, scope: Scope<'_>) {
    if let Scope::Host(..) = scope {
        if scope.runs("control") {
            out.push_str(
                "# control-state: the control service's configuration (the certificates are the host's\n# bundle, ./identities)\nvolumes:\n  control-state:\n",
            );
        }
        return;
    }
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

/// The identity plan of a deployment over several hosts: which host runs which identity, and
/// the bundle directory that holds it (the only place its key is).
pub fn host_identity_plan(plan: &Plan, hosts: &Hosts) -> String {
    let mut out = format!(
        "# Identities of network `{}` over {} hosts\n\nWritten by `diffusion deploy compose --hosts` with the compose files. Each host's\ndirectory `hosts/<host>/` holds its compose file, the network file and `identities/`: the\ncertificates and keys of its own services and no other's. Copy each directory to its host\nonly. The CA (`ca.key`) stays where it was made and is copied to no host; `operator/observer`\nis a read-only identity for your own tools. The swarm stack (`stack.yml`) takes the same\nfiles as secrets.\n\n| identity | host | address | bundle | mounted by |\n|---|---|---|---|---|\n",
        plan.network,
        hosts.hosts.len()
    );
    for id in plan.identities() {
        let host = hosts.host_of(&id.identity);
        let _ = writeln!(
            out,
            "| `{}` | `{}` | `{}` | `hosts/{}/identities/{}` | `{}` |",
            id.identity, host.name, host.address, host.name, id.identity, id.service
        );
    }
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
