#!/usr/bin/env python3
"""Independent, vectorized NumPy reference of the Sayin & Kozat diffusion experiment.

This is the straightforward baseline that the Rust simulator (``diffusion simulate``) is checked
and benchmarked against. It reproduces the numerical example of "Single Bit and Reduced Dimension
Diffusion Strategies Over Distributed Networks" (Sections II-V of the paper) with the network
fixed by the project (docs/algorithms.md).

Experiment
----------
* Network: N = 7 nodes, undirected edges (1-based) 1-2, 1-3, 2-3, 2-4, 3-5, 4-5, 4-6, 5-7, 6-7.
  The neighbourhood N_i contains i itself and the degree is n_i = |N_i| (neighbours + 1).
* Combination matrix (modified Metropolis): lambda_ik = 0.1 / max(n_i, n_k) for linked i != k,
  0 for unlinked pairs, lambda_ii = 1 - sum_{k != i} lambda_ik.
* Data, per trial: w_o ~ N(0, I_m) with m = 6 and beta_i ~ U[0, 1] per node. At every iteration
  each node draws u_i(t) with i.i.d. N(0, 0.1) entries and v_i(t) ~ N(0, 0.1 beta_i), and
  observes d_i(t) = w_o^T u_i(t) + v_i(t).
* Every iteration t = 1..T, for every scheme (all estimates start at 0):
    1. LMS adaptation: e_i = d_i - u_i^T w_i, phi_i = w_i + mu e_i u_i;
    2. exchange and reconstruction of the neighbours' phi_k (scheme dependent);
    3. combination, then the network MSD(t) = mean_i ||w_o - w_i||^2 is recorded.
* Schemes (CSV column names):
    - ``no-cooperation``: w_i = phi_i, mu = 0.03.
    - ``full``: w_i = sum_k lambda_ik phi_k, mu = 0.3.
    - ``reduced-dim-r<r>``: mu = 0.3; one r x m matrix C(t) with i.i.d. N(0, 0.5^2) entries per
      iteration, shared by all nodes; node k sends z_k = C phi_k and every neighbour runs the NLMS
      update a_k += sigma C^T (C C^T)^-1 (z_k - C a_k), sigma = 0.5, a_k(0) = 0.
    - ``single-bit-sign``: mu = 0.3; one vector c(t) with i.i.d. N(0, 0.1^2) entries per
      iteration; node k sends sign(eps_k), eps_k = c^T (phi_k - a_k), and the replica follows the
      sign-LMS update a_k += sigma sign(eps_k) c, sigma = 0.01, a_k(0) = 0.
    - ``single-bit-projection``: mu = 0.3; c(t) as above; node k sends s = sign(c^T phi_k); the
      unit replica a_k (a_k(0) = e_1) is projected onto the half sphere selected by s:
      gamma = 1 - s sign(c^T a_k), a_k <- a_k - gamma (c^T a_k) / (2 ||c||^2) c, a_k <- a_k/||a_k||.
  The compressed schemes combine w_i = lambda_ii phi_i + sum_{k != i} lambda_ik a_k, the
  projection scheme w_i = lambda_ii phi_i + ||phi_i|| sum_{k != i} lambda_ik a_k.
  sign(0) is +1 throughout (the paper's convention).
* Scenarios: ``paper-fig3`` (no-cooperation, full, reduced-dim-r1, single-bit-sign,
  single-bit-projection) and ``paper-fig4`` (full, reduced-dim-r1 ... reduced-dim-r6).

Conventions of this implementation
----------------------------------
* Replicas: every neighbour of node k runs the same deterministic reconstruction from the same
  messages and the same shared C(t)/c(t), so all replicas of a_k are identical (and equal to the
  sender's own copy). One replica per sending node is therefore stored.
* Vectorization: state arrays are shaped (R, N, m) (trials, nodes, dimension); combination is a
  matmul against Lambda; Python loops run only over iterations and schemes.
* Randomness: ``numpy.random.default_rng(seed)`` is split (``Generator.spawn``) into a data stream
  and a projection stream. The data stream draws w_o and beta, then u(t) and v(t) once per
  iteration; every scheme consumes the same data (common random numbers), and the data do not
  depend on which schemes run. The projection stream draws, once per iteration, one standard
  normal m x m matrix G(t) per trial; reduced-dim-r<r> uses C(t) = 0.5 G(t)[:r, :] and both
  single-bit schemes use c(t) = 0.1 G(t)[0, :]. Each scheme thus sees projections with exactly the
  distribution above, drawn independently per trial and per iteration and shared by all nodes of
  a trial; across schemes they are common random numbers too.
* Output: ``DIR/msd.csv`` with header ``iteration,<scheme>,...`` and one row per iteration
  starting at 1; each value is 10 log10 of the linear network MSD averaged over nodes and trials.
  One JSON line on stdout reports the throughput: node_iterations = N * T * R * n_schemes, and
  ``seconds`` is the wall time of the simulation loop (all random draws included; CSV writing
  excluded).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

NUM_NODES = 7
DIMENSION = 6
# Undirected links, 1-based node ids as in docs/algorithms.md.
EDGES = ((1, 2), (1, 3), (2, 3), (2, 4), (3, 5), (4, 5), (4, 6), (5, 7), (6, 7))
COMBINATION_SCALE = 0.1

REGRESSOR_VARIANCE = 0.1
NOISE_VARIANCE_SCALE = 0.1  # sigma_v,i^2 = NOISE_VARIANCE_SCALE * beta_i

MU_COOPERATIVE = 0.3
MU_NO_COOPERATION = 0.03
SIGMA_REDUCED_DIM = 0.5
SIGMA_SINGLE_BIT = 0.01
PROJECTION_STD_REDUCED_DIM = 0.5
PROJECTION_STD_SINGLE_BIT = 0.1

SCENARIOS = {
    "paper-fig3": (
        "no-cooperation",
        "full",
        "reduced-dim-r1",
        "single-bit-sign",
        "single-bit-projection",
    ),
    "paper-fig4": ("full",) + tuple(f"reduced-dim-r{r}" for r in range(1, DIMENSION + 1)),
}


def sign_nonnegative(x: np.ndarray) -> np.ndarray:
    """Elementwise sign with sign(0) = +1, as in the paper."""
    return np.where(x >= 0.0, 1.0, -1.0)


def combination_matrix(num_nodes: int, edges, scale: float = COMBINATION_SCALE) -> np.ndarray:
    """Modified Metropolis weights: scale / max(n_i, n_k) on links, rows summing to one.

    ``edges`` are 1-based undirected pairs; n_i counts node i itself plus its neighbours.
    """
    adjacency = np.zeros((num_nodes, num_nodes), dtype=bool)
    for i, k in edges:
        adjacency[i - 1, k - 1] = adjacency[k - 1, i - 1] = True
    degree = adjacency.sum(axis=1) + 1  # closed neighbourhood size
    lam = np.where(adjacency, scale / np.maximum.outer(degree, degree), 0.0)
    np.fill_diagonal(lam, 1.0 - lam.sum(axis=1))
    return lam


class Scheme:
    """One diffusion scheme: its LMS step size and its exchange/combination step.

    ``combine(phi, basis)`` receives the adapted estimates phi, shaped (R, N, m), and the
    iteration's standard normal projection basis G(t), shaped (R, m, m), and returns the combined
    estimates w, shaped (R, N, m). Stateful schemes keep one replica array per sending node.
    """

    name: str
    mu: float = MU_COOPERATIVE

    def combine(self, phi: np.ndarray, basis: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class NoCooperation(Scheme):
    """Each node keeps its own LMS estimate."""

    name = "no-cooperation"
    mu = MU_NO_COOPERATION

    def combine(self, phi, basis):
        return phi


class FullDiffusion(Scheme):
    """Adapt-then-combine with the exact neighbour estimates."""

    name = "full"

    def __init__(self, lam: np.ndarray):
        self.lam = lam

    def combine(self, phi, basis):
        return self.lam @ phi


class _ReplicaScheme(Scheme):
    """Shared combination w_i = lambda_ii phi_i + sum_{k != i} lambda_ik a_k."""

    def __init__(self, lam: np.ndarray, num_trials: int, initial_replica: np.ndarray):
        self.self_weight = np.diag(lam)[None, :, None]  # (1, N, 1)
        self.neighbour_weights = lam - np.diag(np.diag(lam))  # zero diagonal
        self.replicas = np.broadcast_to(
            initial_replica, (num_trials, lam.shape[0], initial_replica.size)
        ).copy()

    def combine(self, phi, basis):
        self.update_replicas(phi, basis)
        return self.self_weight * phi + self.neighbour_weights @ self.replicas

    def update_replicas(self, phi: np.ndarray, basis: np.ndarray) -> None:
        raise NotImplementedError


class ReducedDimension(_ReplicaScheme):
    """Node k sends z_k = C phi_k (r numbers); neighbours track phi_k by NLMS."""

    def __init__(self, lam, num_trials, rank: int, dimension: int = DIMENSION):
        super().__init__(lam, num_trials, np.zeros(dimension))
        self.rank = rank
        self.name = f"reduced-dim-r{rank}"
        self.sigma = SIGMA_REDUCED_DIM

    def update_replicas(self, phi, basis):
        c = PROJECTION_STD_REDUCED_DIM * basis[:, : self.rank, :]  # (R, r, m)
        c_t = np.swapaxes(c, 1, 2)  # (R, m, r)
        sent = phi @ c_t  # z_k = C phi_k, rows: (R, N, r)
        innovation = sent - self.replicas @ c_t  # z_k - C a_k
        gram = c @ c_t  # C C^T, (R, r, r)
        coeff = np.linalg.solve(gram, np.swapaxes(innovation, 1, 2))  # (R, r, N)
        self.replicas += self.sigma * np.swapaxes(c_t @ coeff, 1, 2)


class SingleBitSign(_ReplicaScheme):
    """Node k sends sign(c^T (phi_k - a_k)); neighbours run sign-LMS on the replica."""

    name = "single-bit-sign"

    def __init__(self, lam, num_trials, dimension: int = DIMENSION):
        super().__init__(lam, num_trials, np.zeros(dimension))
        self.sigma = SIGMA_SINGLE_BIT

    def update_replicas(self, phi, basis):
        c = PROJECTION_STD_SINGLE_BIT * basis[:, 0, :, None]  # (R, m, 1)
        error = (phi - self.replicas) @ c  # eps_k, (R, N, 1)
        self.replicas += self.sigma * sign_nonnegative(error) * np.swapaxes(c, 1, 2)


class SingleBitProjection(_ReplicaScheme):
    """Node k sends sign(c^T phi_k); neighbours keep a unit direction on the matching half sphere.

    The reconstructed directions are scaled by the receiver's ||phi_i|| when combining.
    """

    name = "single-bit-projection"

    def __init__(self, lam, num_trials, dimension: int = DIMENSION):
        first_axis = np.zeros(dimension)
        first_axis[0] = 1.0
        super().__init__(lam, num_trials, first_axis)

    def update_replicas(self, phi, basis):
        c = PROJECTION_STD_SINGLE_BIT * basis[:, 0, :, None]  # (R, m, 1)
        c_row = np.swapaxes(c, 1, 2)  # (R, 1, m)
        sent_bit = sign_nonnegative(phi @ c)  # (R, N, 1)
        replica_projection = self.replicas @ c  # c^T a_k, (R, N, 1)
        gamma = 1.0 - sent_bit * sign_nonnegative(replica_projection)  # 0 or 2
        c_norm_sq = c_row @ c  # (R, 1, 1)
        self.replicas -= gamma * replica_projection / (2.0 * c_norm_sq) * c_row
        self.replicas /= np.linalg.norm(self.replicas, axis=-1, keepdims=True)

    def combine(self, phi, basis):
        self.update_replicas(phi, basis)
        phi_norm = np.linalg.norm(phi, axis=-1, keepdims=True)
        return self.self_weight * phi + phi_norm * (self.neighbour_weights @ self.replicas)


def make_scheme(name: str, lam: np.ndarray, num_trials: int) -> Scheme:
    """Build the scheme called ``name`` (a CSV column name) for ``num_trials`` trials."""
    if name == "no-cooperation":
        return NoCooperation()
    if name == "full":
        return FullDiffusion(lam)
    if name == "single-bit-sign":
        return SingleBitSign(lam, num_trials)
    if name == "single-bit-projection":
        return SingleBitProjection(lam, num_trials)
    if name.startswith("reduced-dim-r"):
        rank = int(name.removeprefix("reduced-dim-r"))
        if not 1 <= rank <= DIMENSION:
            raise ValueError(f"reduced dimension must be in 1..={DIMENSION}, got {rank}")
        return ReducedDimension(lam, num_trials, rank)
    raise ValueError(f"unknown scheme {name!r}")


def simulate(scheme_names, num_iterations: int, num_trials: int, seed: int):
    """Run all schemes on common data and return (msd_linear (T, n_schemes), loop seconds)."""
    lam = combination_matrix(NUM_NODES, EDGES)
    data_rng, projection_rng = np.random.default_rng(seed).spawn(2)

    start = time.perf_counter()
    schemes = [make_scheme(name, lam, num_trials) for name in scheme_names]
    needs_projection = any(not isinstance(s, (NoCooperation, FullDiffusion)) for s in schemes)

    w_o = data_rng.standard_normal((num_trials, DIMENSION))
    beta = data_rng.uniform(0.0, 1.0, (num_trials, NUM_NODES))
    noise_std = np.sqrt(NOISE_VARIANCE_SCALE * beta)  # (R, N)
    regressor_std = math.sqrt(REGRESSOR_VARIANCE)
    w_o_column = w_o[:, :, None]  # (R, m, 1)
    w_o_row = w_o[:, None, :]  # (R, 1, m)

    estimates = [np.zeros((num_trials, NUM_NODES, DIMENSION)) for _ in schemes]
    msd = np.empty((num_iterations, len(schemes)))
    basis = None
    for t in range(num_iterations):
        u = regressor_std * data_rng.standard_normal((num_trials, NUM_NODES, DIMENSION))
        v = noise_std * data_rng.standard_normal((num_trials, NUM_NODES))
        d = (u @ w_o_column)[..., 0] + v  # (R, N)
        if needs_projection:
            basis = projection_rng.standard_normal((num_trials, DIMENSION, DIMENSION))
        for s, scheme in enumerate(schemes):
            w = estimates[s]
            error = d - np.einsum("tnj,tnj->tn", u, w)
            phi = w + (scheme.mu * error)[..., None] * u
            w = scheme.combine(phi, basis)
            estimates[s] = w
            deviation = w - w_o_row
            msd[t, s] = np.einsum("tnj,tnj->", deviation, deviation) / (num_trials * NUM_NODES)
    seconds = time.perf_counter() - start
    return msd, seconds


def write_msd_csv(path: Path, scheme_names, msd_linear: np.ndarray) -> None:
    """Write ``iteration,<scheme>,...`` with the MSD in dB, one row per iteration from 1."""
    msd_db = 10.0 * np.log10(msd_linear)
    with path.open("w", encoding="ascii", newline="") as f:
        f.write(",".join(("iteration",) + tuple(scheme_names)) + "\n")
        for t, row in enumerate(msd_db, start=1):
            f.write(f"{t}," + ",".join(f"{x:.6f}" for x in row) + "\n")


def positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=(
            "Vectorized NumPy reference of the Sayin & Kozat diffusion experiment. Writes "
            "DIR/msd.csv (network MSD in dB per iteration and scheme) and prints one JSON line "
            "with the simulation throughput."
        )
    )
    parser.add_argument(
        "--scenario", choices=sorted(SCENARIOS), default="paper-fig3",
        help="which figure of the paper to reproduce (default: %(default)s)",
    )
    parser.add_argument(
        "--iterations", type=positive_int, default=3000,
        help="iterations T per trial (default: %(default)s)",
    )
    parser.add_argument(
        "--trials", type=positive_int, default=200,
        help="Monte-Carlo trials R, simulated together (default: %(default)s)",
    )
    parser.add_argument(
        "--seed", type=int, default=1,
        help="seed of numpy.random.default_rng (default: %(default)s)",
    )
    parser.add_argument(
        "--out", type=Path, required=True, help="output directory (created if missing)"
    )
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    scheme_names = SCENARIOS[args.scenario]
    msd_linear, seconds = simulate(scheme_names, args.iterations, args.trials, args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    write_msd_csv(args.out / "msd.csv", scheme_names, msd_linear)
    node_iterations = NUM_NODES * args.iterations * args.trials * len(scheme_names)
    report = {
        "node_iterations": node_iterations,
        "seconds": seconds,
        "node_iterations_per_second": node_iterations / seconds,
    }
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
