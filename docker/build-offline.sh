#!/usr/bin/env bash
# Builds a diffusion-net image without any registry: FROM scratch, with a binary built on this
# host, installed as /usr/local/bin/diffusion, and the shared libraries `ldd` says it needs.
#   cargo build --release --bin diffusion --bin diffusion-service
#   docker/build-offline.sh target/release/diffusion diffusion-net:latest                   # full (dashboard)
#   docker/build-offline.sh target/release/diffusion-service diffusion-net-service:latest   # slim
set -euo pipefail
bin="${1:?usage: $0 PATH/TO/diffusion[-service] [TAG]}"
tag="${2:-diffusion-net:latest}"
here="$(cd "$(dirname "$0")" && pwd)"
ctx="$(mktemp -d)"
trap 'rm -rf "$ctx"' EXIT
root="$ctx/rootfs"
mkdir -p "$root/usr/local/bin" "$root/etc/diffusion" "$root/tmp"
chmod 1777 "$root/tmp"
if command -v strip >/dev/null; then
  strip -o "$root/usr/local/bin/diffusion" "$bin"
else
  cp "$bin" "$root/usr/local/bin/diffusion"
fi
# the dynamic loader and every library the binary links, at the same paths
for lib in $(ldd "$bin" | awk '$2 == "=>" && $3 ~ /^\// {print $3} $1 ~ /^\// {print $1}'); do
  mkdir -p "$root$(dirname "$lib")"
  cp -L "$lib" "$root$lib"
done
# name resolution of compose service names (glibc >= 2.34 has files and dns built in)
printf 'hosts: files dns\n' >"$root/etc/nsswitch.conf"
cp "$here/Dockerfile.scratch" "$ctx/Dockerfile"
docker build --quiet -t "$tag" "$ctx" >/dev/null
echo "built $tag from $(basename "$bin") ($(du -sh "$root" | cut -f1) on disk, binary $(du -h "$root/usr/local/bin/diffusion" | cut -f1)): $(docker image inspect -f '{{.Id}}' "$tag")"
