# diffusion-net on a LAN: network `paper` (paper-fig3), 7 nodes, the control API and two zenoh
# routers, one container each, and the rerun dashboard (a web viewer served on WEB_PORT), from
# one build (the command picks the service; the dashboard's image has rerun, the others a slim
# binary). Secured by default. Written by `diffusion deploy compose` (docs/deployment.md,
# "Generate a deployment"): regenerate it rather than edit it.
#
#   docker compose up -d          # builds the image from source the first time (Dockerfile)
#   docker compose cp certs:/certs/token ./token          # the API's bearer token
#   docker compose cp certs:/certs/observer ./observer    # a read-only zenoh identity
#   curl --cacert observer/ca.pem -H "Authorization: Bearer $(cat token)" \
#        https://127.0.0.1:8080/v1/network
#   docker compose down           # `down -v` also deletes the certificates
#   NODE2_CONFIG=sensor.toml docker compose --profile sensor up -d    # node 2 fed by a sensor
#   IDENTITIES=$PWD/ids docker compose -f docker-compose.yml -f docker-compose.offline-ca.yml up -d
#                                 # identities issued elsewhere: no CA key on this host
#
# Security (docs/deployment.md): the one-shot `certs` service fills the certificate volumes once
# (`diffusion certs --if-empty`): a CA, one certificate per identity, the API token. Each
# service mounts only its own identity's volume (`certs-node-1` holds node-1's key and nobody
# else's); the CA key, the token and the observer identity stay in `certs`, which only the
# one-shot mounts. Each router listens on TLS only, requires a client certificate of the CA and
# enforces the ACL generated from the network file (node k puts only on node/k/...; only control
# puts the config). The API speaks HTTPS and requires the token for mutations.
#
# How they find each other: every service is a zenoh client of every router (the network file's
# [routers]: `router-a`, `router-b`), linked to one and failing over to another; nothing relies
# on multicast. To spread them over several hosts, name each router's host in [routers] and
# generate the certificates with `--san <host>` (docs/deployment.md, "Several hosts").
# Configuration: the network file (config/docker/network.toml, mounted read-only at
# /etc/diffusion) and the environment (RUST_LOG, the published ports API_PORT, ZENOH_PORT
# (router-a), ZENOH_PORT_B (router-b), WEB_PORT and GRPC_PORT and the addresses they bind,
# DIFFUSION_IMAGE, DIFFUSION_SERVICE_IMAGE).
#
# The image has no shell: health checks run `diffusion probe`.

# two images from one build (Dockerfile): the full `diffusion` binary for the dashboard (it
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
  router-a:
    condition: service_healthy
  router-b:
    condition: service_healthy

x-node: &node
  <<: *service
  depends_on: *routers-up
  healthcheck:
    # in-process state of the node (plain HTTP inside the container, not published)
    test: ["CMD", "/usr/local/bin/diffusion", "probe", "http://127.0.0.1:9000/healthz"]
    interval: 5s
    timeout: 4s
    retries: 6
    start_period: 30s

services:
  certs:
    <<: *service
    # one-shot: fills the volumes the first time, then exits 0 without writing (--if-empty)
    restart: "no"
    # (--sensors 2: the sensors' identities too, for the optional `sensor` services)
    command: ["certs", "--config", "/etc/diffusion/network.toml", "--out", "/certs", "--if-empty",
              "--sensors", "2"]
    volumes:
      - ./config/docker:/etc/diffusion:ro
      - certs:/certs
      - certs-router-a:/certs/router-a
      - certs-router-b:/certs/router-b
      - certs-control:/certs/control
      - certs-dashboard:/certs/dashboard
      - certs-node-1:/certs/node-1
      - certs-node-2:/certs/node-2
      - certs-node-3:/certs/node-3
      - certs-node-4:/certs/node-4
      - certs-node-5:/certs/node-5
      - certs-node-6:/certs/node-6
      - certs-node-7:/certs/node-7
      - certs-sensor-2:/certs/sensor-2

  # two zenoh routers in a mesh (the network file's [routers]): each enforces the ACL on its own
  # clients' links and links to the others over mutual TLS; every client lists them all and
  # fails over when it loses its router. Spread them over hosts on a LAN (docs/deployment.md).
  router-a:
    <<: *service
    command: ["router", "--config", "/etc/diffusion/network.toml", "--name", "a"]
    volumes:
      - ./config/docker:/etc/diffusion:ro
      - certs-router-a:/certs/router-a:ro
    depends_on:
      <<: *certs-done
    ports:
      - "${ZENOH_BIND:-127.0.0.1}:${ZENOH_PORT:-7447}:7447"
    healthcheck:
      test: ["CMD", "/usr/local/bin/diffusion", "probe", "tcp/127.0.0.1:7447"]
      interval: 2s
      timeout: 2s
      retries: 15

  router-b:
    <<: *service
    command: ["router", "--config", "/etc/diffusion/network.toml", "--name", "b"]
    volumes:
      - ./config/docker:/etc/diffusion:ro
      - certs-router-b:/certs/router-b:ro
    depends_on:
      <<: *certs-done
    ports:
      - "${ZENOH_BIND:-127.0.0.1}:${ZENOH_PORT_B:-7448}:7447"
    healthcheck:
      test: ["CMD", "/usr/local/bin/diffusion", "probe", "tcp/127.0.0.1:7447"]
      interval: 2s
      timeout: 2s
      retries: 15

  control:
    <<: *service
    # HTTPS with the control certificate; mutations need the token (/certs/control/token)
    command: ["control", "--config", "/etc/diffusion/network.toml"]
    volumes:
      - ./config/docker:/etc/diffusion:ro
      - certs-control:/certs/control:ro
      # the version the network runs ([control] state_file): a restart comes back to it
      - control-state:/var/lib/diffusion
    ports:
      - "${API_BIND:-127.0.0.1}:${API_PORT:-8080}:8080"
    depends_on: *routers-up
    healthcheck:
      test: ["CMD", "/usr/local/bin/diffusion", "probe", "https://127.0.0.1:8080/healthz",
             "--ca", "/certs/control/ca.pem"]
      interval: 5s
      timeout: 4s
      retries: 6

  dashboard:
    <<: *diffusion
    # the viewer's URL names the gRPC port, so it is the same inside and outside
    command: ["dashboard", "--config", "/etc/diffusion/network.toml", "--serve",
              "--web-port", "${WEB_PORT:-9090}", "--grpc-port", "${GRPC_PORT:-9876}",
              "--viewer-bind", "0.0.0.0"]
    volumes:
      - ./config/docker:/etc/diffusion:ro
      - certs-dashboard:/certs/dashboard:ro
    ports:
      - "${VIEWER_BIND:-127.0.0.1}:${WEB_PORT:-9090}:${WEB_PORT:-9090}"
      - "${VIEWER_BIND:-127.0.0.1}:${GRPC_PORT:-9876}:${GRPC_PORT:-9876}"
    depends_on: *routers-up
    healthcheck:
      test: ["CMD", "/usr/local/bin/diffusion", "probe", "http://127.0.0.1:${WEB_PORT:-9090}/"]
      interval: 5s
      timeout: 4s
      retries: 6
      start_period: 20s

  node1:
    <<: *node
    command: ["node", "--config", "/etc/diffusion/network.toml", "--id", "1", "--health", "0.0.0.0:9000"]
    volumes:
      - ./config/docker:/etc/diffusion:ro
      - certs-node-1:/certs/node-1:ro

  node2:
    <<: *node
    # NODE2_CONFIG=sensor.toml (with the `sensor` profile): node 2 iterates on sensor-2's samples
    command: ["node", "--config", "/etc/diffusion/${NODE2_CONFIG:-network.toml}", "--id", "2",
              "--health", "0.0.0.0:9000"]
    volumes:
      - ./config/docker:/etc/diffusion:ro
      - certs-node-2:/certs/node-2:ro

  node3:
    <<: *node
    command: ["node", "--config", "/etc/diffusion/network.toml", "--id", "3", "--health", "0.0.0.0:9000"]
    volumes:
      - ./config/docker:/etc/diffusion:ro
      - certs-node-3:/certs/node-3:ro

  node4:
    <<: *node
    command: ["node", "--config", "/etc/diffusion/network.toml", "--id", "4", "--health", "0.0.0.0:9000"]
    volumes:
      - ./config/docker:/etc/diffusion:ro
      - certs-node-4:/certs/node-4:ro

  node5:
    <<: *node
    command: ["node", "--config", "/etc/diffusion/network.toml", "--id", "5", "--health", "0.0.0.0:9000"]
    volumes:
      - ./config/docker:/etc/diffusion:ro
      - certs-node-5:/certs/node-5:ro

  node6:
    <<: *node
    command: ["node", "--config", "/etc/diffusion/network.toml", "--id", "6", "--health", "0.0.0.0:9000"]
    volumes:
      - ./config/docker:/etc/diffusion:ro
      - certs-node-6:/certs/node-6:ro

  node7:
    <<: *node
    command: ["node", "--config", "/etc/diffusion/network.toml", "--id", "7", "--health", "0.0.0.0:9000"]
    volumes:
      - ./config/docker:/etc/diffusion:ro
      - certs-node-7:/certs/node-7:ro

  # optional (profile `sensor`): an external sensor replaying observations into node 2
  # (diffusion feed, as sensor-2: its certificate may only put on node/2/samples); run node 2
  # with NODE2_CONFIG=sensor.toml so that it takes them. SENSOR_DATA: a directory holding
  # node-2.csv (rows u1..um,d; default config/docker/sensor).
  sensor2:
    <<: *service
    profiles: ["sensor"]
    command: ["feed", "--config", "/etc/diffusion/${NODE2_CONFIG:-network.toml}", "--node", "2",
              "--csv", "/data/node-2.csv", "--loop"]
    volumes:
      - ./config/docker:/etc/diffusion:ro
      - ${SENSOR_DATA:-./config/docker/sensor}:/data:ro
      - certs-sensor-2:/certs/sensor-2:ro
    depends_on: *routers-up

# control-state: the control service's configuration; the certificates: `certs` (CA key,
# token, observer) is mounted by the one-shot only, `certs-<identity>` by its service only
volumes:
  control-state:
  certs:
  certs-router-a:
  certs-router-b:
  certs-control:
  certs-dashboard:
  certs-node-1:
  certs-node-2:
  certs-node-3:
  certs-node-4:
  certs-node-5:
  certs-node-6:
  certs-node-7:
  certs-sensor-2:
