#!/usr/bin/env python3
"""Compare the Rust simulator against the NumPy reference: throughput and MSD curves.

Runs ``BIN simulate --scenario S --iterations T --trials R --seed SEED --out DIR1`` and
``bench/numpy_sim.py`` with the same arguments into DIR2, times both with wall-clock
(``time.perf_counter`` around ``subprocess.run``, so process start-up is included), and reads
both ``msd.csv`` files (header ``iteration,<scheme>,...``, MSD in dB, one row per iteration from 1).

Reported:
* node-iterations per second of each program, node_iterations = N * T * R * n_schemes with
  T and n_schemes taken from each CSV (rows, columns - 1) and N = 7, and the ratio rust/numpy;
* per scheme: steady-state MSD of each (mean of the *linear* MSD over the last 10% of the
  iterations, in dB), their difference, the max |difference| of the dB curves from iteration 100
  on, and the first iteration at which each curve comes within 1 dB of its own steady state.

A scheme is flagged when the steady states differ by more than 0.5 dB, when the curves differ by
more than 1 dB from iteration 100 on, or when it is missing from one of the CSVs. The exit status
is 0 even with flags, unless ``--strict`` is given (then 1). Failures to run either program or to
parse its output exit with status 2. The two programs use different random streams, so the
curves agree only up to Monte-Carlo noise (a few tenths of a dB at 200 trials).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

NUM_NODES = 7
NUMPY_SIM = Path(__file__).resolve().parent / "numpy_sim.py"


class ComparisonError(Exception):
    """A program failed or wrote output that cannot be compared."""


def read_msd_csv(path: Path) -> dict[str, list[float]]:
    """Read ``iteration,<scheme>,...`` into {scheme: [dB per iteration]}, checking iterations."""
    try:
        with path.open(newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except OSError as err:
        raise ComparisonError(f"cannot read {path}: {err}") from err
    if not rows or not rows[0] or rows[0][0].strip() != "iteration":
        raise ComparisonError(f"{path}: header must start with 'iteration'")
    header = [name.strip() for name in rows[0]]
    schemes = header[1:]
    if not schemes or len(set(schemes)) != len(schemes):
        raise ComparisonError(f"{path}: no scheme columns or duplicate scheme names")
    curves: dict[str, list[float]] = {name: [] for name in schemes}
    for line_number, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        if len(row) != len(header):
            raise ComparisonError(f"{path}:{line_number}: expected {len(header)} fields")
        try:
            iteration = int(row[0])
            values = [float(x) for x in row[1:]]
        except ValueError as err:
            raise ComparisonError(f"{path}:{line_number}: {err}") from err
        expected = len(curves[schemes[0]]) + 1
        if iteration != expected:
            raise ComparisonError(
                f"{path}:{line_number}: iteration {iteration}, expected {expected}"
            )
        for name, value in zip(schemes, values):
            if not math.isfinite(value):
                raise ComparisonError(f"{path}:{line_number}: non-finite MSD for {name}")
            curves[name].append(value)
    if not curves[schemes[0]]:
        raise ComparisonError(f"{path}: no data rows")
    return curves


def steady_state_db(curve_db: list[float]) -> float:
    """Mean of the linear MSD over the last 10% of the iterations (at least one), in dB."""
    tail = curve_db[-max(1, len(curve_db) // 10):]
    return 10.0 * math.log10(sum(10.0 ** (x / 10.0) for x in tail) / len(tail))


def first_within(curve_db: list[float], target_db: float, tolerance_db: float) -> int | None:
    """First iteration (1-based) whose MSD is within ``tolerance_db`` of ``target_db``."""
    for iteration, value in enumerate(curve_db, start=1):
        if abs(value - target_db) <= tolerance_db:
            return iteration
    return None


def run_timed(command: list[str], label: str) -> tuple[float, str]:
    """Run ``command``; return (wall seconds, stdout). Raise ComparisonError on failure."""
    start = time.perf_counter()
    try:
        result = subprocess.run(command, capture_output=True, text=True)
    except OSError as err:
        raise ComparisonError(f"cannot start {label} ({command[0]}): {err}") from err
    seconds = time.perf_counter() - start
    if result.returncode != 0:
        raise ComparisonError(
            f"{label} exited with status {result.returncode}: {' '.join(command)}\n"
            f"{result.stderr.strip()}"
        )
    return seconds, result.stdout


def throughput(curves: dict[str, list[float]], trials: int, seconds: float) -> dict:
    iterations = len(next(iter(curves.values())))
    node_iterations = NUM_NODES * iterations * trials * len(curves)
    return {
        "seconds": seconds,
        "node_iterations": node_iterations,
        "node_iterations_per_second": node_iterations / seconds,
    }


def compare_curves(rust: dict, numpy: dict, args: argparse.Namespace) -> dict[str, dict]:
    """Per-scheme comparison; every scheme of either CSV appears, in the Rust CSV's order."""
    names = list(rust) + [name for name in numpy if name not in rust]
    schemes = {}
    for name in names:
        entry: dict = {"flags": []}
        for label, curves in (("rust", rust), ("numpy", numpy)):
            if name in curves:
                ss = steady_state_db(curves[name])
                entry[f"{label}_steady_state_db"] = ss
                entry[f"{label}_converged_iteration"] = first_within(
                    curves[name], ss, args.convergence_band_db
                )
            else:
                entry["flags"].append(f"missing from {label} CSV")
        if name in rust and name in numpy:
            diff = entry["rust_steady_state_db"] - entry["numpy_steady_state_db"]
            entry["steady_state_difference_db"] = diff
            start = args.curve_from_iteration - 1
            pairs = list(zip(rust[name], numpy[name]))[start:]
            max_diff = max((abs(a - b) for a, b in pairs), default=None)
            entry["max_curve_difference_db"] = max_diff
            if abs(diff) > args.steady_state_tolerance_db:
                entry["flags"].append(
                    f"steady states differ by {diff:+.3f} dB (> {args.steady_state_tolerance_db})"
                )
            if max_diff is not None and max_diff > args.curve_tolerance_db:
                entry["flags"].append(
                    f"curves differ by {max_diff:.3f} dB from iteration "
                    f"{args.curve_from_iteration} on (> {args.curve_tolerance_db})"
                )
        entry["flagged"] = bool(entry["flags"])
        schemes[name] = entry
    return schemes


def format_number(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def print_report(report: dict) -> None:
    print(
        f"scenario {report['scenario']}: iterations {report['iterations']}, "
        f"trials {report['trials']}, seed {report['seed']}, nodes {NUM_NODES}"
    )
    print(f"throughput (wall clock, best of {report['repeat']} runs each, process start included):")
    for label in ("rust", "numpy"):
        run = report[label]
        print(
            f"  {label:<6} {run['node_iterations_per_second']:>14.4g} node-iterations/s"
            f"  ({run['node_iterations']} node-iterations in {run['seconds']:.3f} s)"
        )
    if "loop_node_iterations_per_second" in report["numpy"]:
        print(
            "  numpy simulation loop alone: "
            f"{report['numpy']['loop_node_iterations_per_second']:.4g} node-iterations/s"
        )
    print(f"  ratio rust/numpy: {report['ratio_rust_over_numpy']:.3g}")
    print(
        f"\n{'scheme':<24}{'rust ss dB':>11}{'numpy ss dB':>12}{'diff dB':>9}"
        f"{'max|curve diff| dB':>20}{'rust conv':>10}{'numpy conv':>11}  status"
    )
    print(
        f"{'':<24}{'':>11}{'':>12}{'':>9}"
        f"{'(t >= ' + str(report['curve_from_iteration']) + ')':>20}"
        f"{'(' + str(report['convergence_band_db']) + ' dB)':>10}{'':>11}"
    )
    for name, entry in report["schemes"].items():
        print(
            f"{name:<24}"
            f"{format_number(entry.get('rust_steady_state_db'), '.3f'):>11}"
            f"{format_number(entry.get('numpy_steady_state_db'), '.3f'):>12}"
            f"{format_number(entry.get('steady_state_difference_db'), '+.3f'):>9}"
            f"{format_number(entry.get('max_curve_difference_db'), '.3f'):>20}"
            f"{format_number(entry.get('rust_converged_iteration'), 'd'):>10}"
            f"{format_number(entry.get('numpy_converged_iteration'), 'd'):>11}"
            f"  {'FLAG: ' + '; '.join(entry['flags']) if entry['flagged'] else 'ok'}"
        )
    flagged = report["flagged_schemes"]
    print(f"\n{len(flagged)} scheme(s) flagged" + (f": {', '.join(flagged)}" if flagged else ""))


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=(
            "Run the Rust simulator and the NumPy reference on the same scenario, then compare "
            "their throughput and MSD curves."
        )
    )
    parser.add_argument(
        "--bin", required=True,
        help="the Rust 'diffusion' binary, e.g. target/release/diffusion",
    )
    parser.add_argument(
        "--scenario", default="paper-fig3", choices=("paper-fig3", "paper-fig4"),
        help="scenario passed to both programs (default: %(default)s)",
    )
    parser.add_argument(
        "--iterations", type=int, default=3000, help="iterations T (default: %(default)s)"
    )
    parser.add_argument(
        "--trials", type=int, default=200, help="Monte-Carlo trials R (default: %(default)s)"
    )
    parser.add_argument("--seed", type=int, default=1, help="seed for both (default: %(default)s)")
    parser.add_argument(
        "--repeat", type=int, default=3,
        help="runs of each program, alternating; the fastest of each is reported (default: %(default)s)",
    )
    parser.add_argument(
        "--strict", action="store_true", help="exit with status 1 if any scheme is flagged"
    )
    parser.add_argument(
        "--json", action="store_true", help="print the report as one JSON object instead of text"
    )
    parser.add_argument(
        "--keep", type=Path, metavar="DIR",
        help="write the outputs to DIR/rust and DIR/numpy and keep them (default: a temporary "
        "directory, removed afterwards)",
    )
    parser.add_argument(
        "--steady-state-tolerance-db", type=float, default=0.5,
        help="flag steady states differing by more than this (default: %(default)s)",
    )
    parser.add_argument(
        "--curve-tolerance-db", type=float, default=1.0,
        help="flag curves differing by more than this (default: %(default)s)",
    )
    parser.add_argument(
        "--curve-from-iteration", type=int, default=100,
        help="first iteration of the curve comparison (default: %(default)s)",
    )
    parser.add_argument(
        "--convergence-band-db", type=float, default=1.0,
        help="a curve has converged at the first iteration within this many dB of its steady "
        "state (default: %(default)s)",
    )
    args = parser.parse_args(argv)
    for name in ("iterations", "trials", "curve_from_iteration", "repeat"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1")
    return args


def run_comparison(args: argparse.Namespace, work_dir: Path) -> dict:
    common = [
        "--scenario", args.scenario,
        "--iterations", str(args.iterations),
        "--trials", str(args.trials),
        "--seed", str(args.seed),
    ]
    rust_dir, numpy_dir = work_dir / "rust", work_dir / "numpy"
    # Best of --repeat runs each, alternating, so that a burst of load on a shared machine
    # does not decide the ratio. The outputs are deterministic, so any run's files will do.
    rust_seconds = numpy_seconds = float("inf")
    numpy_stdout = ""
    for _ in range(args.repeat):
        seconds, _ = run_timed([args.bin, "simulate", *common, "--out", str(rust_dir)], "rust")
        rust_seconds = min(rust_seconds, seconds)
        seconds, stdout = run_timed(
            [sys.executable, str(NUMPY_SIM), *common, "--out", str(numpy_dir)], "numpy_sim.py"
        )
        if seconds < numpy_seconds:
            numpy_seconds, numpy_stdout = seconds, stdout
    rust_curves = read_msd_csv(rust_dir / "msd.csv")
    numpy_curves = read_msd_csv(numpy_dir / "msd.csv")

    rust = throughput(rust_curves, args.trials, rust_seconds)
    numpy = throughput(numpy_curves, args.trials, numpy_seconds)
    try:
        loop = json.loads(numpy_stdout.strip().splitlines()[-1])
        numpy["loop_seconds"] = loop["seconds"]
        numpy["loop_node_iterations_per_second"] = loop["node_iterations_per_second"]
    except (IndexError, KeyError, ValueError) as err:
        raise ComparisonError(f"numpy_sim.py printed no throughput JSON: {err}") from err

    schemes = compare_curves(rust_curves, numpy_curves, args)
    return {
        "scenario": args.scenario,
        "iterations": args.iterations,
        "trials": args.trials,
        "seed": args.seed,
        "repeat": args.repeat,
        "rust": rust,
        "numpy": numpy,
        "ratio_rust_over_numpy": rust["node_iterations_per_second"]
        / numpy["node_iterations_per_second"],
        "curve_from_iteration": args.curve_from_iteration,
        "convergence_band_db": args.convergence_band_db,
        "schemes": schemes,
        "flagged_schemes": [name for name, entry in schemes.items() if entry["flagged"]],
    }


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        if args.keep is not None:
            args.keep.mkdir(parents=True, exist_ok=True)
            report = run_comparison(args, args.keep)
        else:
            with tempfile.TemporaryDirectory(prefix="diffusion-compare-") as tmp:
                report = run_comparison(args, Path(tmp))
    except ComparisonError as err:
        print(f"compare.py: error: {err}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(report))
    else:
        print_report(report)
    return 1 if args.strict and report["flagged_schemes"] else 0


if __name__ == "__main__":
    sys.exit(main())
