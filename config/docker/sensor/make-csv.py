#!/usr/bin/env python3
"""Writes node-2.csv, the observations the compose file's `sensor` service replays into node 2
(`diffusion feed --csv`): one row `u1..u6,d` per sample, d = w_o^T u + v, with w_o the target of
config/docker/sensor.toml (paper-fig3's at the default seed), u ~ N(0, 0.1 I), v ~ N(0, 0.05).
Deterministic (seeded): the checked-in file is its output.

    python3 config/docker/sensor/make-csv.py [--rows 2000] [--out config/docker/sensor/node-2.csv]
"""
import argparse
import pathlib
import random
import tomllib

here = pathlib.Path(__file__).resolve().parent
p = argparse.ArgumentParser()
p.add_argument("--rows", type=int, default=2000)
p.add_argument("--out", default=str(here / "node-2.csv"))
a = p.parse_args()
with open(here.parent / "sensor.toml", "rb") as f:
    w = tomllib.load(f)["source"]["target"]
rng = random.Random(2)
with open(a.out, "w") as f:
    f.write(",".join(f"u{j + 1}" for j in range(len(w))) + ",d\n")
    for _ in range(a.rows):
        u = [rng.gauss(0, 0.1 ** 0.5) for _ in w]
        d = sum(x * y for x, y in zip(u, w)) + rng.gauss(0, 0.05 ** 0.5)
        f.write(",".join(f"{x:.6f}" for x in u + [d]) + "\n")
