#!/usr/bin/env python3
"""A client that is not ours: zenoh's Python package (eclipse-zenoh, PyPI) and protobuf classes
generated from proto/ by protoc (grpcio-tools). It connects to a running deployment, subscribes
to every node's updates and telemetry, and decodes each message. Exits non-zero unless every
node was heard from (at least --min messages of each kind) and every message decoded.

With --ca/--cert/--key it speaks mutual TLS as the identity of the certificate (the secured
deployment's `observer`, say). --expect-nothing turns it into the stranger's test: it succeeds
only if the session is refused or hears no message at all. --forge-as K publishes well-formed
lies for --seconds instead of listening: updates claiming node K on node/K/update (a seq far
ahead, values near the sanity bound) and a plausible, stable configuration one version ahead
of --config-version; the caller checks that nothing changed. --budget B counts every message
payload byte under diffusion/<network>/** instead, per node, over the iterations between its
first and last telemetry report heard, and exits non-zero if a node published more than B
bytes per iteration (the wire budget of `diffusion run`: 16 for adaptive-single-bit, 4 for
batched-single-bit-x16).

    pip install -r .ci/requirements-compose.txt
    python3 .ci/outside_client.py --connect tcp/127.0.0.1:7447 --network paper --nodes 7
    python3 .ci/outside_client.py --connect tls/127.0.0.1:7447 --ca observer/ca.pem \
        --cert observer/cert.pem --key observer/key.pem
"""
import argparse
import collections
import importlib
import json
import math
import pathlib
import sys
import tempfile
import threading
import time

from grpc_tools import protoc
import zenoh

ROOT = pathlib.Path(__file__).resolve().parent.parent


def generated_module():
    out = pathlib.Path(tempfile.mkdtemp(prefix="diffusion-pb-"))
    proto_dir = ROOT / "proto"
    rc = protoc.main(
        ["protoc", f"-I{proto_dir}", f"--python_out={out}", "diffusion/v1/diffusion.proto"]
    )
    if rc != 0:
        sys.exit(f"protoc failed ({rc})")
    sys.path.insert(0, str(out))
    return importlib.import_module("diffusion.v1.diffusion_pb2")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", required=True, help="zenoh endpoint, e.g. tcp/127.0.0.1:7447")
    ap.add_argument("--network", default="paper")
    ap.add_argument("--nodes", type=int, default=7)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--min", type=int, default=50, help="updates per node")
    ap.add_argument("--min-telemetry", type=int, default=3,
                    help="telemetry reports per node (a node reports twice per second)")
    ap.add_argument("--budget", type=float, metavar="B",
                    help="count every byte instead: at most B bytes per node-iteration")
    ap.add_argument("--ca", help="the deployment's CA certificate (PEM)")
    ap.add_argument("--cert", help="this client's certificate (PEM), for mutual TLS")
    ap.add_argument("--key", help="this client's private key (PEM)")
    ap.add_argument("--expect-nothing", action="store_true",
                    help="succeed only if refused or nothing is heard")
    ap.add_argument("--forge-as", type=int, metavar="K", help="publish lies as node K")
    ap.add_argument("--links", type=int, default=9,
                    help="edges of the network's graph (the paper's: 9), for --forge-as")
    ap.add_argument("--config-version", type=int, default=0,
                    help="the version the network runs (--forge-as publishes the next one)")
    ap.add_argument("--msd-of", metavar="K,...",
                    help="print the mean MSD of these nodes over --seconds, from the MSD of "
                         "every iteration their telemetry carries (msd_trace)")
    args = ap.parse_args()
    pb = generated_module()

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("client"))
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    tls = "transport/link/tls"
    if args.ca:
        conf.insert_json5(f"{tls}/root_ca_certificate", json.dumps(args.ca))
    if args.cert and args.key:
        conf.insert_json5(f"{tls}/connect_certificate", json.dumps(args.cert))
        conf.insert_json5(f"{tls}/connect_private_key", json.dumps(args.key))
        conf.insert_json5(f"{tls}/enable_mtls", "true")
    if args.forge_as:
        return forge(pb, conf, args)
    if args.budget is not None:
        return budget(pb, conf, args)
    if args.msd_of:
        return mean_msd(pb, conf, args)
    counts = collections.Counter()
    failures = []
    lock = threading.Lock()

    def handler(kind, message_type):
        def on_sample(sample):
            key = str(sample.key_expr)
            try:
                node = int(key.split("/")[3])
                msg = message_type()
                msg.ParseFromString(sample.payload.to_bytes())
                sender = msg.sender
                ok = sender == node and msg.seq >= 1
                if kind == "update":
                    ok = ok and msg.WhichOneof("payload") is not None
                else:
                    ok = ok and len(msg.estimate) > 0
                with lock:
                    if ok:
                        counts[(kind, node)] += 1
                    else:
                        failures.append((key, str(msg)[:200]))
            except Exception as e:  # a message that does not decode
                with lock:
                    failures.append((key, repr(e)))
        return on_sample

    try:
        session = zenoh.open(conf)
    except Exception as e:  # zenoh refuses to open when no link comes up
        if args.expect_nothing:
            print(json.dumps({"refused": str(e)[:200]}))
            return
        raise
    prefix = f"diffusion/{args.network}/node/*"
    subs = [
        session.declare_subscriber(f"{prefix}/update", handler("update", pb.Update)),
        session.declare_subscriber(f"{prefix}/telemetry", handler("telemetry", pb.Telemetry)),
    ]
    time.sleep(args.seconds)
    for s in subs:
        s.undeclare()
    session.close()
    with lock:
        report = {
            f"{kind} node {k}": counts[(kind, k)]
            for kind in ("update", "telemetry")
            for k in range(1, args.nodes + 1)
        }
        bad = list(failures)
    print(json.dumps({"decoded": report, "failed": len(bad)}))
    if args.expect_nothing:
        heard = sum(report.values()) + len(bad)
        if heard:
            sys.exit(f"a client that should hear nothing heard {heard} messages")
        return
    missing = [name for name, c in report.items()
               if c < (args.min if name.startswith("update") else args.min_telemetry)]
    if bad:
        sys.exit(f"{len(bad)} messages did not decode, e.g. {bad[:3]}")
    if missing:
        sys.exit(f"fewer than {args.min} updates or {args.min_telemetry} reports from: {missing}")


def mean_msd(pb, conf, args):
    """The network MSD of nodes --msd-of over --seconds: per node the mean (linear) of the MSD
    of every iteration its reports cover (each report's msd_trace: q(t) in units of 0.05 dB,
    value i the step q(first_seq + i) - q(first_seq + i - 1), q before first_seq taken as 0),
    then the mean over the nodes, in dB. Thousands of iterations per node instead of a few
    readings of the latest MSD: a figure that moves by a tenth of a dB, not by several."""
    wanted = {int(k) for k in args.msd_of.split(",")}
    sums = collections.defaultdict(float)
    counts = collections.Counter()
    lock = threading.Lock()

    def on_sample(sample):
        try:
            msg = pb.Telemetry()
            msg.ParseFromString(sample.payload.to_bytes())
        except Exception:
            return
        if msg.sender not in wanted or not msg.msd_trace:
            return
        q, total = 0, 0.0
        for step in msg.msd_trace:
            q += step
            total += 10 ** (q * 0.05 / 10)
        with lock:
            sums[msg.sender] += total
            counts[msg.sender] += len(msg.msd_trace)

    session = zenoh.open(conf)
    sub = session.declare_subscriber(f"diffusion/{args.network}/node/*/telemetry", on_sample)
    time.sleep(args.seconds)
    sub.undeclare()
    session.close()
    with lock:
        missing = sorted(wanted - {k for k in counts if counts[k] > 0})
        if missing:
            sys.exit(f"no MSD trace from nodes {missing} in {args.seconds} s")
        means = [sums[k] / counts[k] for k in sorted(wanted)]
        print(json.dumps({"msd_db": 10 * math.log10(sum(means) / len(means)),
                          "iterations": {k: counts[k] for k in sorted(wanted)}}))


def budget(pb, conf, args):
    """Every payload byte under the network's prefix, per node and kind; iterations from the
    nodes' own telemetry: the bytes after a node's first report and up to its last are what it
    published for the iterations between them."""
    lock = threading.Lock()
    nodes = {k: {"bytes": collections.Counter(), "first": None, "last": None}
             for k in range(1, args.nodes + 1)}
    others = collections.Counter()

    def on_sample(sample):
        key = str(sample.key_expr)
        payload = sample.payload.to_bytes()
        parts = key.split("/")
        with lock:
            node = None
            if len(parts) >= 5 and parts[2] == "node" and parts[3].isdigit():
                node = nodes.get(int(parts[3]))
            if node is None:
                others[parts[-1]] += len(payload)
                return
            kind = parts[4]
            node["bytes"][kind] += len(payload)
            if kind == "telemetry":
                t = pb.Telemetry()
                t.ParseFromString(payload)
                mark = (t.seq, dict(node["bytes"]))
                if node["first"] is None:
                    node["first"] = mark
                if node["last"] is None or t.seq > node["last"][0]:
                    node["last"] = mark

    session = zenoh.open(conf)
    sub = session.declare_subscriber(f"diffusion/{args.network}/**", on_sample)
    time.sleep(args.seconds)
    sub.undeclare()
    session.close()
    report, over, silent = {}, [], []
    with lock:
        for k, node in nodes.items():
            if node["first"] is None or node["last"][0] <= node["first"][0]:
                silent.append(k)
                continue
            (a, before), (b, after) = node["first"], node["last"]
            per = {kind: (after.get(kind, 0) - before.get(kind, 0)) / (b - a) for kind in after}
            total = sum(per.values())
            report[f"node {k}"] = {"iterations": b - a, "bytes_per_iteration": round(total, 3),
                                   **{kind: round(v, 3) for kind, v in per.items()}}
            if total > args.budget:
                over.append((k, round(total, 3)))
        rest = dict(others)
    print(json.dumps({"budget": args.budget, "nodes": report, "not_a_node": rest}))
    if silent:
        sys.exit(f"nodes without two telemetry reports: {silent}")
    if over:
        sys.exit(f"over the budget of {args.budget} bytes per node-iteration: {over}")


def forge(pb, conf, args):
    """Well-formed lies as node K for --seconds: what the ACL must keep from every node."""
    session = zenoh.open(conf)
    prefix = f"diffusion/{args.network}"
    k = args.forge_as
    n = args.nodes
    lie = pb.Update(sender=k, seq=1 << 40, config_version=args.config_version)
    lie.full.values.extend([9000.0] * 6)
    config = pb.NetworkConfig(version=args.config_version + 1, nodes=n)
    config.scheme.full.SetInParent()
    config.mu.extend([0.01] * n)
    config.sigma.extend([0.0] * n)
    config.projection_std = 1.0
    # no cooperation: every self weight 1, every link 0 (the links of a symmetric matrix once)
    config.self_weights.extend([1.0] * n)
    config.symmetric = True
    config.link_weights.extend([0.0] * args.links)
    sent = 0
    deadline = time.time() + args.seconds
    while time.time() < deadline:
        lie.seq += 1
        session.put(f"{prefix}/node/{k}/update", lie.SerializeToString())
        session.put(f"{prefix}/config", config.SerializeToString())
        sent += 2
        time.sleep(0.01)
    session.close()
    print(json.dumps({"forged_as": k, "published": sent}))


if __name__ == "__main__":
    main()
