#!/usr/bin/env python3
"""A client that is not ours: zenoh's Python package (eclipse-zenoh, PyPI) and protobuf classes
generated from proto/ by protoc (grpcio-tools). It connects to a running deployment, subscribes
to every node's updates and telemetry, and decodes each message. Exits non-zero unless every
node was heard from (at least --min messages of each kind) and every message decoded.

    pip install -r .ci/requirements-compose.txt
    python3 .ci/outside_client.py --connect tcp/127.0.0.1:7447 --network paper --nodes 7
"""
import argparse
import collections
import importlib
import json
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
    ap.add_argument("--min", type=int, default=50, help="messages of each kind per node")
    args = ap.parse_args()
    pb = generated_module()

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("client"))
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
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

    session = zenoh.open(conf)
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
    missing = [name for name, c in report.items() if c < args.min]
    if bad:
        sys.exit(f"{len(bad)} messages did not decode, e.g. {bad[:3]}")
    if missing:
        sys.exit(f"fewer than {args.min} messages from: {missing}")


if __name__ == "__main__":
    main()
