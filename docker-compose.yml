# diffusion-net on a LAN: the paper's 7 nodes, the control API and a zenoh router, one
# container each, and the rerun dashboard (a web viewer served on WEB_PORT), all from one image (the `diffusion` binary; the command picks the service).
#
#   docker compose up -d          # builds the image from source the first time (Dockerfile)
#   curl localhost:8080/v1/network
#   docker compose down
#
# How they find each other: every service is a zenoh client of `router` (tcp/router:7447,
# config/docker/network.toml); nothing relies on multicast. To spread the nodes over several
# hosts, run `router` (and `control`) on one host, publish port 7447, and on the others run
# only node services whose network file connects to tcp/<router-host>:7447 (README,
# "Containers on a LAN"). Configuration: the network file (mounted read-only at
# /etc/diffusion) and the environment (RUST_LOG, DIFFUSION_API_TOKEN, the published ports
# API_PORT, ZENOH_PORT, WEB_PORT and GRPC_PORT and the addresses they bind, DIFFUSION_IMAGE).
#
# The image has no shell: health checks run `diffusion probe`.

x-diffusion: &diffusion
  image: ${DIFFUSION_IMAGE:-diffusion-net:latest}
  build: .
  restart: unless-stopped
  stop_grace_period: 15s
  environment:
    RUST_LOG: ${RUST_LOG:-info}
  volumes:
    - ./config/docker:/etc/diffusion:ro

x-node: &node
  <<: *diffusion
  depends_on:
    router:
      condition: service_healthy
  healthcheck:
    test: ["CMD", "/usr/local/bin/diffusion", "probe", "http://127.0.0.1:9000/healthz"]
    interval: 5s
    timeout: 4s
    retries: 6
    start_period: 30s

services:
  router:
    <<: *diffusion
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
    ports:
      - "${ZENOH_BIND:-127.0.0.1}:${ZENOH_PORT:-7447}:7447"
    healthcheck:
      test: ["CMD", "/usr/local/bin/diffusion", "probe", "tcp/127.0.0.1:7447"]
      interval: 2s
      timeout: 2s
      retries: 15

  control:
    <<: *diffusion
    # --insecure: without DIFFUSION_API_TOKEN the API (published on API_BIND, loopback by
    # default) takes mutations from anyone who reaches it; set the token to close it
    command: ["control", "--config", "/etc/diffusion/network.toml", "--insecure"]
    environment:
      RUST_LOG: ${RUST_LOG:-info}
      DIFFUSION_API_TOKEN: ${DIFFUSION_API_TOKEN:-}
    ports:
      - "${API_BIND:-127.0.0.1}:${API_PORT:-8080}:8080"
    depends_on:
      router:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "/usr/local/bin/diffusion", "probe", "http://127.0.0.1:8080/healthz"]
      interval: 5s
      timeout: 4s
      retries: 6

  dashboard:
    <<: *diffusion
    # the viewer's URL names the gRPC port, so it is the same inside and outside
    command: ["dashboard", "--config", "/etc/diffusion/network.toml", "--serve",
              "--web-port", "${WEB_PORT:-9090}", "--grpc-port", "${GRPC_PORT:-9876}",
              "--viewer-bind", "0.0.0.0"]
    ports:
      - "${VIEWER_BIND:-127.0.0.1}:${WEB_PORT:-9090}:${WEB_PORT:-9090}"
      - "${VIEWER_BIND:-127.0.0.1}:${GRPC_PORT:-9876}:${GRPC_PORT:-9876}"
    depends_on:
      router:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "/usr/local/bin/diffusion", "probe", "http://127.0.0.1:${WEB_PORT:-9090}/"]
      interval: 5s
      timeout: 4s
      retries: 6
      start_period: 20s

  node1:
    <<: *node
    command: ["node", "--config", "/etc/diffusion/network.toml", "--id", "1", "--health", "0.0.0.0:9000"]

  node2:
    <<: *node
    command: ["node", "--config", "/etc/diffusion/network.toml", "--id", "2", "--health", "0.0.0.0:9000"]

  node3:
    <<: *node
    command: ["node", "--config", "/etc/diffusion/network.toml", "--id", "3", "--health", "0.0.0.0:9000"]

  node4:
    <<: *node
    command: ["node", "--config", "/etc/diffusion/network.toml", "--id", "4", "--health", "0.0.0.0:9000"]

  node5:
    <<: *node
    command: ["node", "--config", "/etc/diffusion/network.toml", "--id", "5", "--health", "0.0.0.0:9000"]

  node6:
    <<: *node
    command: ["node", "--config", "/etc/diffusion/network.toml", "--id", "6", "--health", "0.0.0.0:9000"]

  node7:
    <<: *node
    command: ["node", "--config", "/etc/diffusion/network.toml", "--id", "7", "--health", "0.0.0.0:9000"]
