#!/usr/bin/env bash
# Simulator benchmarks, each a ratio or a rate measured in one run on this machine:
#  1. paper-fig3 and paper-fig4: Rust simulator vs the vectorized NumPy reference (bench/numpy_sim.py)
#     on the same work, with node-iterations per second and their ratio (bench/compare.py);
#  2. the 1000-node random geometric network (m = 10, scenarios/rgg-1000.toml): node-iterations/s.
# Usage: bench/run.sh            (builds the release binary; installs numpy from bench/requirements.txt)
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet --bin diffusion
bin="${CARGO_TARGET_DIR:-target}/release/diffusion"
python3 -c 'import numpy' 2>/dev/null || pip install --quiet -r bench/requirements.txt
echo "== paper-fig3 (10000 iterations, 100 trials): Rust vs NumPy"
python3 bench/compare.py --bin "$bin" --scenario paper-fig3 --iterations 10000 --trials 100
echo
echo "== paper-fig4 (2000 iterations, 100 trials): Rust vs NumPy"
python3 bench/compare.py --bin "$bin" --scenario paper-fig4 --iterations 2000 --trials 100
echo
echo "== rgg-1000 (1000 nodes, m = 10, 4 schemes, 1000 iterations, 4 trials)"
out=$(mktemp -d); trap 'rm -rf "$out"' EXIT
"$bin" simulate --scenario scenarios/rgg-1000.toml --out "$out" --quiet
