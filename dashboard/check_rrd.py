#!/usr/bin/env python3
"""Check a diffusion-net dashboard recording (.rrd) with rerun's own Python SDK.

For CI: loads the file with the `rerun-sdk==0.36.3` package (the SDK version must match the
Rust crate that wrote it), reads `network/msd_db` on the `iteration` timeline, prints the
number of rows and the last values, and exits non-zero when the entity is missing, has fewer
rows than `--min-rows`, repeats or goes back on an iteration (the dashboard logs one value per
iteration), or holds a NaN. `--nodes N` also requires `nodes/<k>/msd_db` for k = 1..=N.

    pip install 'rerun-sdk[datafusion]==0.36.3'
    python3 dashboard/check_rrd.py run.rrd --min-rows 100 --nodes 7

Reading goes through rerun 0.36's recording API: `rerun.experimental.RrdReader` loads the
recording store into a `ChunkStore`, whose `reader(index=...)` is the dataframe query (a
DataFusion DataFrame; the same query as `rr.server.Server(...).client().get_dataset(...)`
without starting a server). Without the `datafusion` extra the script falls back to reading
the chunks of the entity directly (pyarrow only, which `rerun-sdk` always brings).

Exit status: 0 valid, 1 invalid (the message says why), 2 the file cannot be read.
"""

from __future__ import annotations

import argparse
import math
import sys

ENTITY = "/network/msd_db"
TIMELINE = "iteration"
SCALARS = "Scalars:scalars"


def fail(code: int, message: str) -> None:
    print(f"check_rrd: {message}", file=sys.stderr)
    sys.exit(code)


def entity_paths(store) -> set[str]:
    """Entity paths that hold scalars, from the store's schema."""
    paths = set()
    for column in store.schema():
        name = getattr(column, "name", str(column))
        if name.endswith(":" + SCALARS):
            paths.add(name[: -len(SCALARS) - 1])
    return paths


def rows_dataframe(store, entity: str) -> list[tuple[int, list[float]]]:
    """(iteration, values) of `entity` through the dataframe API (needs datafusion)."""
    table = store.reader(index=TIMELINE, contents=entity).to_arrow_table()
    column = f"{entity}:{SCALARS}"
    if column not in table.column_names:
        return []
    data = table.to_pydict()
    return [
        (int(t), list(v))
        for t, v in zip(data[TIMELINE], data[column])
        if t is not None and v is not None
    ]


def rows_chunks(reader, recording, entity: str) -> list[tuple[int, list[float]]]:
    """(iteration, values) of `entity`, chunk by chunk (pyarrow only)."""
    out = []
    for chunk in reader.stream(store=recording):
        if chunk.entity_path != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if TIMELINE not in names or SCALARS not in names:
            continue
        times = batch.column(TIMELINE).to_pylist()
        values = batch.column(SCALARS).to_pylist()
        out.extend((int(t), list(v)) for t, v in zip(times, values) if t is not None and v is not None)
    out.sort(key=lambda row: row[0])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("rrd", help="the .rrd file")
    parser.add_argument("--entity", default=ENTITY, help=f"entity to check (default {ENTITY})")
    parser.add_argument("--min-rows", type=int, default=1, help="fewest rows accepted (default 1)")
    parser.add_argument("--nodes", type=int, default=0, help="also require nodes/<k>/msd_db for k = 1..=N")
    parser.add_argument("--last", type=int, default=5, help="how many of the last values to print")
    parser.add_argument("--steady-state-db", type=float, default=None,
                        help="expected steady state (dB): the mean of the linear MSD over the last "
                             "10%% of the rows must be within --tolerance-db of it")
    parser.add_argument("--tolerance-db", type=float, default=1.0)
    args = parser.parse_args()
    entity = "/" + args.entity.lstrip("/")

    try:
        import rerun
        from rerun.experimental import RrdReader
    except ImportError as e:
        fail(2, f"rerun-sdk is not installed ({e}): pip install 'rerun-sdk[datafusion]==0.36.3'")
    version = getattr(rerun, "__version__", "?")
    if not str(version).startswith("0.36."):
        print(f"check_rrd: warning: rerun-sdk {version}, the dashboard writes 0.36.3", file=sys.stderr)

    try:
        reader = RrdReader(args.rrd)
        recordings = reader.recordings()
    except Exception as e:  # noqa: BLE001 - any failure to read is a usage error here
        fail(2, f"cannot read {args.rrd}: {e}")
    if not recordings:
        fail(1, f"{args.rrd} holds no recording (only {len(reader.blueprints())} blueprint(s))")
    recording = recordings[0]
    store = reader.stream(store=recording).collect()
    present = entity_paths(store)

    try:
        import datafusion  # noqa: F401

        rows = rows_dataframe(store, entity)
        how = "dataframe"
    except ImportError:
        rows = rows_chunks(reader, recording, entity)
        how = "chunks"

    print(f"{args.rrd}: recording {recording.recording_id!r} of {recording.application_id!r}, "
          f"{len(present)} scalar entities, read via {how}")
    if entity not in present or not rows:
        fail(1, f"{entity} is missing (scalar entities: {', '.join(sorted(present)) or 'none'})")
    iterations = [t for t, _ in rows]
    print(f"{entity}: {len(rows)} rows, iterations {iterations[0]}..{iterations[-1]}")
    for t, v in rows[-args.last:]:
        print(f"  iteration {t}: {', '.join(f'{x:.3f}' for x in v)}")

    problems = []
    if len(rows) < args.min_rows:
        problems.append(f"{len(rows)} rows, fewer than --min-rows {args.min_rows}")
    repeated = [b for a, b in zip(iterations, iterations[1:]) if b <= a]
    if repeated:
        problems.append(f"iterations repeat or go back (e.g. {repeated[0]})")
    if any(len(v) != 1 for _, v in rows):
        problems.append("a row without exactly one value")
    if any(isinstance(x, float) and math.isnan(x) for _, v in rows for x in v):
        problems.append("a NaN value")
    if args.steady_state_db is not None and rows:
        tail = [v[0] for _, v in rows[-max(1, len(rows) // 10):]]
        steady = 10 * math.log10(sum(10 ** (x / 10) for x in tail) / len(tail))
        print(f"{entity}: mean over the last {len(tail)} rows {steady:.2f} dB "
              f"(expected {args.steady_state_db:.2f} ± {args.tolerance_db} dB)")
        if abs(steady - args.steady_state_db) > args.tolerance_db:
            problems.append(f"steady state {steady:.2f} dB is not within {args.tolerance_db} dB "
                            f"of {args.steady_state_db:.2f} dB")
    missing = [k for k in range(1, args.nodes + 1) if f"/nodes/{k}/msd_db" not in present]
    if missing:
        problems.append(f"no nodes/<k>/msd_db for k in {missing}")
    if problems:
        fail(1, "; ".join(problems))
    print("check_rrd: ok")


if __name__ == "__main__":
    main()
