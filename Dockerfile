# diffusion-net: two images from one build. The command picks the service (node, control,
# router, certs, probe, dashboard, run).
#   docker build -t diffusion-net:latest .                                  # the full binary (dashboard)
#   docker build --target service -t diffusion-net-service:latest .         # slim: no rerun
#   docker run --rm diffusion-net-service:latest --help
# Without registry access, docker/build-offline.sh builds equivalent images FROM scratch from
# binaries built on the host (what the tests use).
FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked --bin diffusion --bin diffusion-service \
 && strip -o /diffusion target/release/diffusion \
 && strip -o /diffusion-service target/release/diffusion-service

# node, control, router, certs: the slim binary, under the same name
FROM debian:bookworm-slim AS service
COPY --from=build /diffusion-service /usr/local/bin/diffusion
# network files are mounted here (see docker-compose.yml)
WORKDIR /etc/diffusion
ENTRYPOINT ["/usr/local/bin/diffusion"]
CMD ["--help"]

# the dashboard (and everything else): the full binary; the default target
FROM debian:bookworm-slim AS full
COPY --from=build /diffusion /usr/local/bin/diffusion
WORKDIR /etc/diffusion
ENTRYPOINT ["/usr/local/bin/diffusion"]
CMD ["--help"]
