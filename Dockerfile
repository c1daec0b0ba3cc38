# diffusion-net: one image, the `diffusion` binary; the service picks the subcommand
# (node, control, router, dashboard, run). Built from source with the official Rust image,
# run on a slim Debian:
#   docker build -t diffusion-net:latest .
#   docker run --rm diffusion-net:latest --help
# Without registry access, docker/build-offline.sh builds an equivalent image FROM scratch from
# a binary built on the host (what the tests use).
FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked --bin diffusion \
 && strip -o /diffusion target/release/diffusion

FROM debian:bookworm-slim
COPY --from=build /diffusion /usr/local/bin/diffusion
# network files are mounted here (see docker-compose.yml)
WORKDIR /etc/diffusion
ENTRYPOINT ["/usr/local/bin/diffusion"]
CMD ["--help"]
