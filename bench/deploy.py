#!/usr/bin/env python3
"""A container deployment of any size on this machine, measured: `diffusion deploy compose`
writes it from a network file (default: the built-in 100-node `frontier-rgg`, 3 routers,
20 Hz), docker compose runs it, and this script reports

* the time from `up` until every container is healthy and control hears from every node;
* the network MSD over the last --window seconds (the mean over every iteration the nodes'
  telemetry carries, from the observer identity: .ci/outside_client.py --msd-of) against the
  simulator's trial of the same seed over the same iterations (`diffusion simulate --trials 1`);
* memory per container (docker stats), and CPU per node-iteration (the node containers' CPU
  over --window seconds, divided by the node-iterations the network ran meanwhile);
* one router killed: how long until control hears from every node again.

It needs the two binaries built (`cargo build --release --bins`), Docker with docker-compose,
and the Python packages of .ci/requirements-compose.txt. CI does not run it (the compose test
runs a 20-node deployment); its figures are in docs/benchmarks.md.

    python3 bench/deploy.py --bin target/release/diffusion [--scenario frontier-rgg]
        [--routers 3] [--rate-hz 20] [--seconds 150] [--window 30]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import re
import shutil
import socket
import ssl
import subprocess
import sys
import tempfile
import time
import urllib.request

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))


def log(msg: str) -> None:
    print(f"[{time.time() - START:7.1f} s] {msg}", flush=True)


def run(*args, env=None, check=True, capture=True) -> str:
    r = subprocess.run(list(args), capture_output=capture, text=True,
                       env=None if env is None else {**os.environ, **env})
    if check and r.returncode != 0:
        sys.exit(f"{' '.join(args[:4])}...: exit {r.returncode}: {r.stderr[-2000:]}")
    return r.stdout if capture else ""


def free_ports(n: int) -> list[int]:
    socks = [socket.socket() for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


class Api:
    def __init__(self, port: int, ca: str, token: str):
        self.base = f"https://127.0.0.1:{port}"
        self.tls = ssl.create_default_context(cafile=ca)
        self.token = token

    def get(self, path: str):
        req = urllib.request.Request(self.base + path)
        req.add_header("authorization", f"Bearer {self.token}")
        with urllib.request.urlopen(req, timeout=30, context=self.tls) as r:
            return json.load(r)


def wait(what: str, cond, timeout: float, every: float = 1.0):
    deadline = time.time() + timeout
    while True:
        try:
            v = cond()
        except Exception:  # the API not up yet, a container restarting
            v = None
        if v:
            return v
        if time.time() > deadline:
            sys.exit(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(every)


def mem_mib(text: str) -> float:
    m = re.match(r"([\d.]+)\s*([KMG]i?B)", text)
    if not m:
        return float("nan")
    scale = {"KiB": 1 / 1024, "KB": 1 / 1024, "MiB": 1, "MB": 1, "GiB": 1024, "GB": 1024}
    return float(m.group(1)) * scale.get(m.group(2), 1)


def cpu_seconds(cid: str) -> float:
    """Total CPU time of a container so far (cgroup v2 cpu.stat, or v1 cpuacct)."""
    pid = run("docker", "inspect", "-f", "{{.State.Pid}}", cid).strip()
    try:
        with open(f"/proc/{pid}/cgroup") as f:
            path = f.read().strip().split("\n")[0].split(":", 2)[2]
        with open(f"/sys/fs/cgroup{path}/cpu.stat") as f:
            for line in f:
                if line.startswith("usage_usec"):
                    return int(line.split()[1]) / 1e6
    except OSError:
        pass
    # fallback: the main process's own CPU time (/proc/<pid>/stat utime + stime)
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bin", required=True, help="the diffusion binary (diffusion-service beside it)")
    ap.add_argument("--scenario", default="frontier-rgg")
    ap.add_argument("--scheme", default="full")
    ap.add_argument("--routers", type=int, default=3)
    ap.add_argument("--rate-hz", type=float, default=20.0)
    ap.add_argument("--seconds", type=float, default=150.0,
                    help="how long the network runs before the MSD window ends")
    ap.add_argument("--window", type=float, default=30.0)
    ap.add_argument("--keep", action="store_true", help="leave the deployment running")
    a = ap.parse_args()
    binary = os.path.abspath(a.bin)
    service_bin = os.path.join(os.path.dirname(binary), "diffusion-service")
    project = f"dnetbench{os.getpid()}"
    image, service_image = f"diffusion-net:bench-{os.getpid()}", f"diffusion-net-service:bench-{os.getpid()}"
    work = tempfile.mkdtemp(prefix="dnet-bench-")
    ports = free_ports(4 + a.routers)
    env = {"COMPOSE_PROJECT_NAME": project, "DIFFUSION_IMAGE": image,
           "DIFFUSION_SERVICE_IMAGE": service_image, "API_PORT": str(ports[0]),
           "WEB_PORT": str(ports[1]), "GRPC_PORT": str(ports[2])}
    names = [chr(ord("a") + i) for i in range(a.routers)]
    for i, name in enumerate(names):
        env["ZENOH_PORT" if i == 0 else f"ZENOH_PORT_{name.upper()}"] = str(ports[3 + i])
    os.environ.update(env)
    try:
        bench(a, binary, service_bin, work, project, image, service_image, names)
    finally:
        if not a.keep:
            compose = os.path.join(work, "deploy", "docker-compose.yml")
            if os.path.exists(compose):
                run("docker-compose", "-f", compose, "down", "-v", "-t", "20", check=False)
            run("docker", "image", "rm", "-f", image, service_image, check=False)
            shutil.rmtree(work, ignore_errors=True)


def bench(a, binary, service_bin, work, project, image, service_image, names) -> None:
    # the network file: the compose one, for this scenario, rate and telemetry
    with open(os.path.join(ROOT, "config/docker/network.toml")) as f:
        text = f.read()
    text = (text.replace('network = "paper"', 'network = "bench"')
            .replace('scenario = "paper-fig3"', f'scenario = "{a.scenario}"')
            .replace('scheme = "full"', f'scheme = "{a.scheme}"')
            .replace("rate_hz = 200.0", f"rate_hz = {a.rate_hz}")
            .replace("telemetry_hz = 2.0", "telemetry_hz = 1.0"))
    source = os.path.join(work, "network.toml")
    with open(source, "w") as f:
        f.write(text)
    out = os.path.join(work, "deploy")
    run(binary, "deploy", "compose", "--config", source, "--routers", str(a.routers), "--out", out)
    compose = os.path.join(out, "docker-compose.yml")
    dc = lambda *args, check=True: run("docker-compose", "-f", compose, *args, check=check)  # noqa: E731
    for b, img in ((binary, image), (service_bin, service_image)):
        run(os.path.join(ROOT, "docker/build-offline.sh"), b, img)
    nodes = len(re.findall(r"^  node\d+:$", open(compose).read(), re.M))
    log(f"deploy compose: {nodes} nodes over {a.routers} routers at {a.rate_hz} Hz ({a.scenario}, {a.scheme})")

    t0 = time.time()
    dc("up", "-d", "--no-build")
    certs = wait("the certs one-shot", lambda: run(
        "docker", "ps", "-aq", "--filter", f"label=com.docker.compose.project={project}",
        "--filter", "label=com.docker.compose.service=certs", "--filter", "status=exited").strip(), 300)
    local = os.path.join(work, "certs")
    os.makedirs(local)
    for item in ("ca.pem", "token", "observer"):
        run("docker", "cp", f"{certs}:/certs/{item}", os.path.join(local, item))
    api = Api(int(os.environ["API_PORT"]), os.path.join(local, "ca.pem"),
              open(os.path.join(local, "token")).read().strip())
    wait(f"{nodes} nodes heard of", lambda: api.get("/healthz")["nodes_alive"] == nodes, 900, 2)
    alive = time.time() - t0
    services = dc("config", "--services").split()
    cids = {s: dc("ps", "-q", s).strip() for s in services if s != "certs"}
    wait("every container healthy", lambda: all(
        run("docker", "inspect", "-f", "{{.State.Health.Status}}", c).strip() == "healthy"
        for c in cids.values()), 900, 3)
    healthy = time.time() - t0
    log(f"{nodes} nodes heard of {alive:.1f} s after up, all {len(cids)} containers healthy after {healthy:.1f} s")

    # run, then the MSD window with the CPU of the node containers over it
    node_cids = [c for s, c in cids.items() if s.startswith("node")]
    time.sleep(max(0.0, a.seconds - a.window - (time.time() - t0)))
    seq = lambda: sum(api.get(f"/v1/nodes/{k}")["live"]["seq"] for k in range(1, nodes + 1))  # noqa: E731
    cpu0, seq0, w0 = sum(cpu_seconds(c) for c in node_cids), seq(), time.time()
    obs = os.path.join(local, "observer")
    r = subprocess.run([sys.executable, os.path.join(ROOT, ".ci/outside_client.py"), "--network", "bench",
                        "--nodes", str(nodes), "--connect", f"tls/127.0.0.1:{os.environ['ZENOH_PORT']}",
                        "--ca", os.path.join(local, "ca.pem"), "--cert", os.path.join(obs, "cert.pem"),
                        "--key", os.path.join(obs, "key.pem"), "--seconds", str(a.window),
                        "--msd-of", ",".join(str(k) for k in range(1, nodes + 1))],
                       capture_output=True, text=True, timeout=a.window + 120)
    if r.returncode != 0:
        sys.exit(f"outside client: {r.stdout} {r.stderr}")
    networked = json.loads(r.stdout.strip().splitlines()[-1])["msd_db"]
    cpu1, seq1, w1 = sum(cpu_seconds(c) for c in node_cids), seq(), time.time()
    iterations = seq1 - seq0
    cpu_per_iteration = (cpu1 - cpu0) / max(1, iterations)
    live = [api.get(f"/v1/nodes/{k}")["live"] for k in range(1, nodes + 1)]
    seqs = sorted(l["seq"] for l in live)
    first, last = max(1, seqs[0] - int(a.window * a.rate_hz)), seqs[-1]
    # the simulator's trial of the same seed, over the same iterations
    sim_dir = os.path.join(work, "sim")
    run(binary, "simulate", "--scenario", a.scenario, "--trials", "1", "--iterations", str(last),
        "--quiet", "--out", sim_dir)
    with open(os.path.join(sim_dir, "msd.csv")) as f:
        rows = list(csv.DictReader(f))
    column = next(c for c in rows[0] if c != "iteration" and c.startswith(a.scheme))
    lin = [10 ** (float(r[column]) / 10) for r in rows if first <= int(r["iteration"]) <= last]
    simulated = 10 * math.log10(sum(lin) / len(lin))
    log(f"network MSD over the last {a.window:.0f} s (iterations ~{first}..{last}): {networked:.2f} dB; "
        f"the simulator's trial of the same seed over them {simulated:.2f} dB ({networked - simulated:+.2f} dB)")

    stats = run("docker", "stats", "--no-stream", "--format", "{{.Name}}\t{{.MemUsage}}",
                *cids.values())
    mem = {}
    for line in stats.strip().splitlines():
        name, usage = line.split("\t")
        mem[name] = mem_mib(usage.split("/")[0].strip())
    node_mem = [v for k, v in mem.items() if re.search(r"node\d+", k)]
    other = {k.split("_")[-2] if "_" in k else k: round(v, 1) for k, v in mem.items()
             if not re.search(r"node\d+", k)}
    log(f"memory: nodes {min(node_mem):.1f}..{max(node_mem):.1f} MiB (median "
        f"{sorted(node_mem)[len(node_mem) // 2]:.1f}); others {other}")
    log(f"CPU: {cpu_per_iteration * 1e6:.0f} us per node-iteration ({iterations} node-iterations "
        f"in {w1 - w0:.1f} s, {(cpu1 - cpu0) / (w1 - w0):.2f} cores for the node containers)")

    # one router killed: every node heard from again
    killed = f"router-{names[0]}"
    k0 = time.time()
    run("docker", "kill", cids[killed])

    def all_heard():
        ls = [api.get(f"/v1/nodes/{k}")["live"] for k in range(1, nodes + 1)]
        return all(l["alive"] and l["last_seen_secs"] < time.time() - k0 for l in ls)
    wait("every node heard from after the router kill", all_heard, 120, 0.2)
    log(f"{killed} killed: control heard from all {nodes} nodes again after {time.time() - k0:.1f} s")
    print(json.dumps({
        "nodes": nodes, "routers": a.routers, "rate_hz": a.rate_hz, "scenario": a.scenario,
        "scheme": a.scheme, "alive_after_s": round(alive, 1), "healthy_after_s": round(healthy, 1),
        "msd_db": round(networked, 2), "simulated_msd_db": round(simulated, 2),
        "node_memory_mib": [round(min(node_mem), 1), round(max(node_mem), 1)],
        "cpu_us_per_node_iteration": round(cpu_per_iteration * 1e6, 1),
        "router_failover_s": round(time.time() - k0, 1),
    }))


START = time.time()
if __name__ == "__main__":
    main()
