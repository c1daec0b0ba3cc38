#!/usr/bin/env python3
"""Checks a docker-compose deployment of diffusion-net through its REST API and telemetry.
Run by .ci/compose-test, which builds the image and sets COMPOSE_PROJECT_NAME, API_PORT,
ZENOH_PORT, DIFFUSION_IMAGE and DIFFUSION_SERVICE_IMAGE (the slim image of the nodes). Each step prints what it measured.

The deployment is secured (the compose file's default): the test takes the CA, the API
token, the observer's and node 3's identities out of the one-shot `certs` container, as an
operator would, and talks HTTPS with the token."""
import calendar
import http.client
import io
import json
import math
import os
import shutil
import ssl
import subprocess
import sys
import tarfile
import tempfile
import time
import tomllib
import urllib.error
import urllib.request

import compose_hosts

API = f"https://127.0.0.1:{os.environ['API_PORT']}"
PORT = os.environ["ZENOH_PORT"]
ZENOH = f"tls/127.0.0.1:{PORT}"
WEB = f"http://127.0.0.1:{os.environ['WEB_PORT']}/"
PROJECT = os.environ["COMPOSE_PROJECT_NAME"]
NODES = 7
ROUTERS = ["router-a", "router-b"]
# the nodes' rate (config/docker/network.toml), for counts of iterations as seconds
with open("config/docker/network.toml", "rb") as f:
    RATE_HZ = tomllib.load(f)["node"]["rate_hz"]
SERVICES = ROUTERS + ["control", "dashboard"] + [f"node{k}" for k in range(1, NODES + 1)]
PORT_B = os.environ["ZENOH_PORT_B"]
# a link silent this long is dead (services/node/src/router_link.rs, LEASE)
LEASE = 3.0
START = time.time()
CERTS = tempfile.mkdtemp(prefix="diffusion-compose-certs-")
TLS = None  # the SSL context trusting the deployment's CA, once fetched
TOKEN = None


def log(msg):
    print(f"[{time.time() - START:6.1f} s] {msg}", flush=True)


def dc(*args, check=True, env=None):
    r = subprocess.run(["docker-compose", *args], capture_output=True, text=True,
                       env=None if env is None else {**os.environ, **env})
    if check and r.returncode != 0:
        sys.exit(f"docker-compose {' '.join(args)} failed: {r.stderr}")
    return r.stdout


def docker(*args, check=True):
    r = subprocess.run(["docker", *args], capture_output=True, text=True)
    if check and r.returncode != 0:
        sys.exit(f"docker {' '.join(args)} failed: {r.stderr}")
    return r.stdout


def request(method, path, body=None, token=True):
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(API + path, data=data, method=method)
    if data is not None:
        req.add_header("content-type", "application/json")
    if token and TOKEN:
        req.add_header("authorization", f"Bearer {TOKEN}")
    try:
        with urllib.request.urlopen(req, timeout=30, context=TLS) as r:
            return r.status, json.load(r)
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read() or b"null")


def request_text(path):
    """A text endpoint (/metrics): its body."""
    req = urllib.request.Request(API + path, method="GET")
    if TOKEN:
        req.add_header("authorization", f"Bearer {TOKEN}")
    with urllib.request.urlopen(req, timeout=30, context=TLS) as r:
        if r.status != 200:
            raise RuntimeError(f"GET {path}: {r.status}")
        return r.read().decode()


def metric(text, name):
    """Per node id, the value of the metric family `name` in a Prometheus text page."""
    out = {}
    for line in text.splitlines():
        if line.startswith(name + '{node="'):
            labels, value = line.rsplit(" ", 1)
            out[int(labels[len(name) + 7:].split('"')[0])] = float(value)
    return out


def expiries():
    """`diffusion_identity_expiry_seconds` of /metrics, in days, by identity."""
    out = {}
    prefix = 'diffusion_identity_expiry_seconds{identity="'
    for line in request_text("/metrics").splitlines():
        if line.startswith(prefix):
            labels, value = line.rsplit(" ", 1)
            out[labels[len(prefix):].split('"')[0]] = float(value) / 86400
    return out


def report(cid):
    """The JSON report a stopped node printed last on its stdout."""
    r = subprocess.run(["docker", "logs", cid], capture_output=True, text=True)
    lines = [l for l in r.stdout.splitlines() if l.startswith("{")]
    if not lines:
        sys.exit(f"no JSON report on the stdout of {cid}: {r.stdout[-500:]} {r.stderr[-500:]}")
    return json.loads(lines[-1])


def get(path):
    status, body = request("GET", path)
    if status != 200:
        raise RuntimeError(f"GET {path}: {status} {body}")
    return body


def live():
    return [get(f"/v1/nodes/{k}").get("live") or {} for k in range(1, NODES + 1)]


def live_inside():
    """`live()` asked from inside the control container (its loopback): during the flood of the
    published API port, whose connections all come from Docker's proxy, as the test's own
    would, this is a client from another address."""
    out = []
    for k in range(1, NODES + 1):
        r = subprocess.run(["docker", "exec", container("control"), "/usr/local/bin/diffusion",
                            "probe", f"https://127.0.0.1:8080/v1/nodes/{k}", "--ca",
                            "/certs/control/ca.pem", "--timeout-secs", "5", "--body"],
                           capture_output=True, text=True)
        if r.returncode != 0:
            sys.exit(f"GET /v1/nodes/{k} from inside control during the flood: {r.stderr}")
        node = json.loads(r.stdout).get("live") or {}
        node["_t"] = time.time()  # when it was read, for rates
        out.append(node)
    return out


def rate(a, b):
    """Node-iterations per second between two `live_inside()` readings."""
    return sum((y["seq"] - x["seq"]) / (y["_t"] - x["_t"]) for x, y in zip(a, b))


def wait(what, cond, timeout):
    deadline = time.time() + timeout
    last = None
    while time.time() < deadline:
        try:
            last = cond()
            if last:
                return last
        except (OSError, RuntimeError, ValueError) as e:
            last = e
        time.sleep(0.5)
    print(dc("logs", "--tail", "30", check=False))
    sys.exit(f"timed out after {timeout} s waiting for: {what} (last: {last})")


def db(x):
    return 10 * math.log10(x)


def network_msd_db(nodes):
    msd = [l["msd"] for l in nodes if l.get("alive") and l.get("msd") is not None]
    return db(sum(msd) / len(msd)) if msd else None


def honest_msd_db(ids, seconds):
    """The network MSD of nodes `ids` over `seconds`, from the MSD of every iteration their
    telemetry carries (the observer's outside client, `--msd-of`): one reading of the latest
    MSD moves by a few dB, this by a tenth of one."""
    out = outside("--connect", ZENOH, *identity("observer"), "--seconds", str(seconds),
                  "--msd-of", ",".join(map(str, ids)), timeout=seconds + 60)
    return json.loads(out)["msd_db"]


def log_time(cid, t0, text, required=True, timeout=10):
    """Seconds from `t0` to the first line of container `cid`'s log since `t0` that holds
    `text` (docker's own timestamps); `None` when none comes within `timeout`."""
    deadline = time.time() + timeout
    since = time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(t0 - 1)) + "Z"
    while True:
        r = subprocess.run(["docker", "logs", "-t", "--since", since, cid],
                           capture_output=True, text=True)
        for line in (r.stdout + r.stderr).splitlines():
            if text in line:
                stamp = line.split(" ", 1)[0]
                whole, _, frac = stamp.rstrip("Z").partition(".")
                t = calendar.timegm(time.strptime(whole, "%Y-%m-%dT%H:%M:%S")) + float(
                    f"0.{frac or 0}")
                if t >= t0 - 0.5:
                    return t - t0
        if time.time() > deadline:
            if required:
                sys.exit(f"{cid}: no log line with {text!r} within {timeout} s")
            return None
        time.sleep(0.2)


def converged(ids, below):
    l = live()
    sel = [l[k - 1] for k in ids]
    m = network_msd_db(sel)
    return m is not None and m < below and all(x.get("alive") for x in sel) and m


def container(service):
    """The container of a service (by id: compose v1 and v2 name them differently)."""
    return dc("ps", "-q", service).strip()


def fetch_certs():
    """The CA, the token and two identities, out of the one-shot `certs` container once it
    exited."""
    global TLS, TOKEN
    wait("the certs one-shot done", lambda: docker(
        "ps", "-aq", "--filter", f"label=com.docker.compose.project={PROJECT}",
        "--filter", "label=com.docker.compose.service=certs", "--filter", "status=exited"
    ).strip(), 120)
    ids = docker("ps", "-aq", "--filter", f"label=com.docker.compose.project={PROJECT}",
                 "--filter", "label=com.docker.compose.service=certs").split()
    if len(ids) != 1:
        sys.exit(f"expected one certs container, got {ids}")
    state = docker("inspect", "-f", "{{.State.Status}} {{.State.ExitCode}}", ids[0]).split()
    if state != ["exited", "0"]:
        sys.exit(f"the certs one-shot: {state}")
    for item in ["ca.pem", "token", "observer", "node-3"]:
        docker("cp", f"{ids[0]}:/certs/{item}", os.path.join(CERTS, item))
    TLS = ssl.create_default_context(cafile=os.path.join(CERTS, "ca.pem"))
    with open(os.path.join(CERTS, "token")) as f:
        TOKEN = f.read().strip()
    log(f"certs one-shot exited 0; took the CA, the token, observer's and node-3's identities")


def outside(*args, timeout=120):
    r = subprocess.run([sys.executable, ".ci/outside_client.py", "--network", "paper",
                        "--nodes", str(NODES), *args], capture_output=True, text=True,
                       timeout=timeout)
    if r.returncode != 0:
        sys.exit(f"outside client {args}: {r.stdout} {r.stderr}")
    return r.stdout.strip().splitlines()[-1]


def identity(name):
    d = os.path.join(CERTS, name)
    return ["--ca", os.path.join(CERTS, "ca.pem"), "--cert", os.path.join(d, "cert.pem"),
            "--key", os.path.join(d, "key.pem")]


def try_live():
    """The nodes' live state, or None while the API cannot tell (no router, a restart)."""
    try:
        return live()
    except (OSError, RuntimeError, ValueError, KeyError, TypeError):
        return None


def health():
    """`GET /healthz` of control: (HTTP status, body); 503 while it has no router."""
    try:
        with urllib.request.urlopen(API + "/healthz", timeout=5, context=TLS) as r:
            return r.status, json.load(r)
    except urllib.error.HTTPError as e:
        return e.code, json.load(e)


def heard_since(t0):
    """Every node alive and heard from after time t0 (its telemetry crossed a router since)."""
    l = try_live()
    if not l:
        return None
    gone = time.time() - t0
    return all(x.get("alive") and x.get("last_seen_secs", 1e9) < gone for x in l) and l


def worst_msd(seconds):
    """The worst network MSD sampled every 0.2 s for `seconds` (the statistic an outage is
    held to: a steady network's samples fluctuate by a few dB too)."""
    worst, end = -1e9, time.time() + seconds
    while time.time() < end:
        l = try_live()
        m = network_msd_db(l) if l else None
        if m is not None:
            worst = max(worst, m)
        time.sleep(0.2)
    return worst


def outage(what, action, bound):
    """Runs `action` (a router lost), then samples the network until every node has been
    heard from again through the routers left: the time that took, and the worst network MSD
    over it and the 5 s after, against the worst over the 8 s before."""
    steady = worst_msd(8.0)
    action()
    # from when the fault is in place (docker's command returned): telemetry sent before it
    # still arrives for a moment and must not count as heard through another router
    t0 = time.time()
    worst, back = steady, None
    while time.time() - t0 < bound + 5:
        l = try_live()
        m = network_msd_db(l) if l else None
        if m is not None:
            worst = max(worst, m)
        if back is None and heard_since(t0 + 0.05):
            back = time.time() - t0
        if back is not None and time.time() - t0 > back + 5:
            break
        time.sleep(0.2)
    if back is None or back > bound:
        print(dc("logs", "--tail", "20", check=False))
        l = try_live() or []
        log("control's view: " + ", ".join(
            f"node {k}: alive {x.get('alive')}, last seen {x.get('last_seen_secs', -1):.1f} s ago"
            for k, x in enumerate(l, 1)))
        sys.exit(f"{what}: not every node heard from again within {bound} s ({back})")
    log(f"{what}: every node heard from again after {back:.1f} s; worst network MSD "
        f"{worst:.2f} dB against {steady:.2f} dB over 8 s before (+{worst - steady:.2f} dB)")
    if worst > steady + 3.0:
        sys.exit(f"{what}: the MSD excursion {worst - steady:.2f} dB is over 3 dB")
    return back


def restarts():
    return {s: int(docker("inspect", "-f", "{{.RestartCount}}", container(s)).strip())
            for s in SERVICES}


def routers_and_floods(running):
    """No single point of failure, no lockout: each router lost in turn, both lost, floods."""
    net = f"{PROJECT}_default"
    # from a converged network, so that an excursion means something
    wait("all 7 converged before the router outages", lambda: converged(range(1, 8), -15.0), 120)
    before = restarts()
    resyncs = [x.get("resyncs", 0) for x in live()]
    # router-a killed (its sockets reset): its clients link through router-b
    # bounds: 3 s (kill) and the lease + 2 s (disconnect), plus one telemetry period (0.5 s)
    # for the node to be heard of through its new router
    outage("router-a killed", lambda: docker("kill", container("router-a")), 3.5)
    status, body = request("PATCH", "/v1/network", {"mu": 0.28})
    if status != 200 or body["outcome"]["applied"] != list(range(1, NODES + 1)):
        sys.exit(f"PATCH during router-a's outage: {status} {body}")
    log(f"PATCH mu during router-a's outage: version {body['version']}, applied by all 7")
    dc("start", "router-a")
    wait("router-a healthy again", lambda: docker(
        "inspect", "-f", "{{.State.Health.Status}}", container("router-a")).strip() == "healthy", 60)
    after = [x.get("resyncs", 0) for x in live()]
    log(f"router-a back; resyncs over its outage {[b - a for a, b in zip(resyncs, after)]}")
    # router-b cut off the network (no reset: its clients find out when the lease expires)
    outage("router-b disconnected", lambda: docker("network", "disconnect", net,
                                                   container("router-b")), LEASE + 2.5)
    # a container connected by hand keeps only its container name: its service name is an alias
    docker("network", "connect", "--alias", "router-b", net, container("router-b"))
    # both routers down for 20 s: nothing exits, everyone reports it, and cooperation
    # resumes within 5 s of one router's return
    dc("stop", "-t", "5", "router-a", "router-b")
    time.sleep(3)
    code, body = health()
    if code != 503 or body.get("status") != "no-router":
        sys.exit(f"control's /healthz without routers: {code} {body}")
    log(f"both routers down: control /healthz {code} {body['status']}: {body['problems'][-1][:100]}")
    time.sleep(17)
    states = {s: docker("inspect", "-f", "{{.State.Status}}", container(s)).strip()
              for s in SERVICES if s not in ROUTERS}
    if any(v != "running" for v in states.values()):
        sys.exit(f"after 20 s without routers: {states}")
    t0 = time.time()
    dc("start", "router-a")
    l = wait("every node heard from through router-a", lambda: heard_since(t0), 30)
    back = time.time() - t0
    log(f"both routers down 20 s: every service kept running; router-a started: every node "
        f"heard from after {back:.1f} s (network MSD {network_msd_db(l):.2f} dB)")
    if back > 5.0 + 3.0:
        sys.exit(f"cooperation resumed {back:.1f} s after router-a's start (5 s allowed, "
                 f"plus its own start)")
    dc("start", "router-b")
    wait("router-b healthy again", lambda: docker(
        "inspect", "-f", "{{.State.Health.Status}}", container("router-b")).strip() == "healthy", 60)
    grew = {s: n - before[s] for s, n in restarts().items() if n != before[s]}
    if any(s not in ROUTERS for s in grew):
        sys.exit(f"services restarted by docker during the router outages: {grew}")
    log(f"no client restarted by docker during the router outages ({grew or 'none'})")

    # a flood from this host against both routers' ports and the API: idle TCP connections
    # and stalled TLS handshakes, re-opened as fast as they are closed. Node 4, restarted
    # meanwhile, links; the others keep their rate; the API answers requests from elsewhere.
    wait("all 7 converged before the flood", lambda: converged(range(1, 8), -10.0), 120)
    # asked the way it is asked under the flood (from inside control), so both rates are
    # taken over the same span
    a = live_inside()
    time.sleep(4)
    b = live_inside()
    quiet = rate(a, b)
    # The flood runs at the lowest CPU priority: on this host it shares the 2 cores with the
    # deployment it attacks, where a real attacker brings its own. The >= 90 % criterion is
    # measured where the attacker's CPU is not the victim's too (failoverbench, benchmarks.md);
    # here the sessions must survive and keep adapting, and the rate is reported.
    flood = subprocess.Popen(
        [sys.executable, ".ci/flood.py", "--idle", "3000", "--stalled", "200", "--seconds", "40",
         "--target", f"127.0.0.1:{PORT}", "--target", f"127.0.0.1:{PORT_B}"],
        stdout=subprocess.PIPE, text=True, preexec_fn=lambda: os.nice(19))
    api_flood = subprocess.Popen(
        [sys.executable, ".ci/flood.py", "--idle", "2000", "--stalled", "0", "--seconds", "40",
         "--churn", "--target", f"127.0.0.1:{os.environ['API_PORT']}"],
        stdout=subprocess.PIPE, text=True, preexec_fn=lambda: os.nice(19))
    try:
        time.sleep(5)
        a = live_inside()
        time.sleep(4)
        b = live_inside()
        flooded = rate(a, b)
        log(f"under the flood the nodes iterate at {flooded:.0f} node-iterations/s "
            f"against {quiet:.0f} before ({100 * flooded / quiet:.0f} %)")
        stalled = [k for k, (x, y) in enumerate(zip(a, b), 1)
                   if not y.get("alive") or y["seq"] <= x["seq"]]
        if stalled:
            sys.exit(f"under the flood nodes {stalled} lost their session or stopped adapting")
        if flooded < 0.5 * quiet:
            sys.exit("the flood starved the linked nodes: under half their rate")
        dc("stop", "-t", "10", "node4")
        wait("node 4 gone", lambda: not live_inside()[3].get("alive"), 30)
        t0 = time.time()
        dc("start", "node4")
        wait("node 4 back during the flood", lambda: (
            lambda l: l[3].get("alive") and l[3].get("last_seen_secs", 1e9) < time.time() - t0
            and l)(live_inside()), 60)
        heard = time.time() - t0
        # its own log says when it had a router link (control's view adds its telemetry period
        # and the docker exec polls of the view, slow under the flood)
        linked = log_time(container("node4"), t0, "of network `paper` running", required=False)
        log(f"node 4 restarted during the flood: linked {linked if linked is None else round(linked, 2)} s "
            f"after its start (its log), heard from by control after {heard:.1f} s")
        ok, asked = 0, 40
        for _ in range(asked):
            r = subprocess.run(["docker", "exec", container("control"), "/usr/local/bin/diffusion",
                                "probe", "https://127.0.0.1:8080/healthz", "--ca",
                                "/certs/control/ca.pem", "--timeout-secs", "2"],
                               capture_output=True, text=True)
            ok += r.returncode == 0
        log(f"the API under a churning flood of 2000 connections: {ok} of {asked} requests from "
            f"another address answered within 2 s")
        if ok < asked:
            sys.exit("the API's flood cut off a request from another address")
    finally:
        # collected on every path: a flood left writing to a closed pipe dies noisily
        for p in (flood, api_flood):
            p.terminate()
        for name, p in (("routers", flood), ("API", api_flood)):
            out, _ = p.communicate(timeout=30)
            log(f"flood of the {name}: {out.strip()}")


def main():
    log("docker-compose up")
    dc("up", "-d", "--no-build")
    fetch_certs()
    wait("control API up, 7 nodes alive",
         lambda: get("/healthz")["nodes_alive"] == NODES, 180)
    wait("every container healthy", lambda: all(
        docker("inspect", "-f", "{{.State.Health.Status}}", container(s)).strip() == "healthy"
        for s in SERVICES), 180)
    log(f"all {len(SERVICES)} containers healthy")
    # the API: HTTPS only, mutations need the token
    status, body = request("PATCH", "/v1/network", {"mu": 0.3}, token=False)
    if status != 401:
        sys.exit(f"PATCH without the token: {status} {body}")
    try:
        urllib.request.urlopen(f"http://127.0.0.1:{os.environ['API_PORT']}/healthz", timeout=5)
        sys.exit("the API answered plaintext HTTP")
    except (urllib.error.URLError, OSError, http.client.HTTPException) as e:
        log(f"API: PATCH without the token 401; plaintext HTTP refused ({type(e).__name__})")
    with urllib.request.urlopen(WEB, timeout=10) as r:
        page = r.read()
    if r.status != 200 or len(page) < 100:
        sys.exit(f"the dashboard's web viewer at {WEB}: {r.status}, {len(page)} bytes")
    log(f"dashboard web viewer at {WEB}: 200, {len(page)} bytes")
    m = wait("full converges below -12 dB", lambda: converged(range(1, 8), -12.0), 180)
    log(f"converged under full: network MSD {m:.2f} dB")
    # secure by default: the shipped network file names no resilience, and version 0 runs it
    v0 = get("/v1/network")
    if v0["version"] != 0 or v0["resilience"] != {"exclude": 1, "window": 100}:
        sys.exit(f"version 0 without the deployment's resilience: {v0}")
    log(f"version 0 runs resilience {v0['resilience']} (the deployment default)")
    days = wait("every identity's expiry in /metrics", lambda: (
        lambda e: len(e) == NODES + 1 and e)(expiries()), 30)
    if not all(800 < d <= 825 for d in days.values()):
        sys.exit(f"/metrics diffusion_identity_expiry_seconds: {days} days")
    log(f"/metrics: seconds to expiry of control and node-1..7 "
        f"({min(days.values()):.1f}..{max(days.values()):.1f} days)")

    # strangers: no certificate (plaintext to the TLS port; TLS trusting the CA but
    # presenting no certificate) see nothing
    for what, args in [("plaintext", ["--connect", f"tcp/127.0.0.1:{PORT}"]),
                       ("TLS without a client certificate",
                        ["--connect", ZENOH, "--ca", os.path.join(CERTS, "ca.pem")])]:
        out = outside(*args, "--seconds", "3", "--expect-nothing")
        log(f"outside client, {what}: nothing heard ({out[:160]})")

    # the observer identity: an outside client (Python zenoh + generated protobuf) decodes
    # every message
    out = outside("--connect", ZENOH, *identity("observer"), "--seconds", "4")
    log(f"outside Python client as observer: {out}")

    # the compression level, on every container
    before = live()
    status, body = request("PATCH", "/v1/network", {"scheme": {"name": "single-bit-sign"}})
    if status != 200 or body["outcome"]["applied"] != list(range(1, 8)):
        sys.exit(f"PATCH single-bit-sign: {status} {body}")
    # every node switched before the PATCH was answered; its telemetry (2 reports per
    # second) tells it within two periods: the window starts after that
    time.sleep(1.5)
    a = live()
    time.sleep(3)
    b = live()
    rates = [(y["payload_bits_sent"] - x["payload_bits_sent"]) / max(1, y["seq"] - x["seq"])
             for x, y in zip(a, b)]
    if any(l["config_version"] != 1 for l in b) or any(r != 1.0 for r in rates):
        sys.exit(f"after the PATCH: versions {[l['config_version'] for l in b]}, bits/iteration {rates}")
    log(f"single-bit-sign on every container: version 1, payload bits per node-iteration {rates} "
        f"(was {before[0]['payload_bits_sent'] / max(1, before[0]['seq']):.0f})")

    # an impostor holding node 3's certificate publishes as node 5 (updates far ahead, with
    # values near the bound) and a plausible configuration version 2: the router's ACL drops
    # both, so no node rejects anything more and none switches
    a = live()
    out = outside("--connect", ZENOH, *identity("node-3"), "--forge-as", "5",
                  "--config-version", "1", "--seconds", "3")
    time.sleep(1)
    b = live()
    rejected = [y["updates_rejected"] - x["updates_rejected"] for x, y in zip(a, b)]
    versions = [l["config_version"] for l in b]
    m = network_msd_db(b)
    if any(rejected) or any(v != 1 for v in versions) or m is None or m > -10:
        sys.exit(f"after node 3's forgeries: rejected {rejected}, versions {versions}, MSD {m}")
    log(f"node-3's certificate forging node 5 and a config ({out}): rejected deltas "
        f"{rejected}, versions {versions}, MSD {m:.2f} dB")

    # the control service restarted: it comes back to the version the nodes run (its state
    # file, on the control-state volume), not the network file's version 0
    shown = get("/v1/network")
    dc("restart", "-t", "15", "control")
    wait("control back, 7 nodes alive", lambda: get("/healthz")["nodes_alive"] == NODES, 60)
    again = get("/v1/network")
    if again != shown:
        sys.exit(f"after a restart of control: {again} (was {shown})")
    status, body = request("PATCH", "/v1/network", {"mu": 0.3})
    if status != 200 or body["version"] != shown["version"] + 1 \
            or body["network"]["scheme"] != shown["scheme"]:
        sys.exit(f"PATCH mu after the restart: {status} {body}")
    log(f"control restarted: GET /v1/network unchanged (version {shown['version']}, "
        f"{shown['scheme']['name']}); PATCH mu -> version {body['version']}, same scheme")
    running = body["version"]

    # the control container recreated with its volume removed (a lost state file): it adopts
    # the configuration the live nodes serve on node/<k>/config, not the network file's
    shown = get("/v1/network")
    dc("stop", "-t", "15", "control")
    dc("rm", "-f", "control")
    docker("volume", "rm", f"{PROJECT}_control-state")
    dc("up", "-d", "--no-build", "--no-deps", "control")
    wait("control recreated, 7 nodes alive", lambda: get("/healthz")["nodes_alive"] == NODES, 90)
    again = get("/v1/network")
    if again != shown:
        sys.exit(f"control without its state file: {again} (was {shown})")
    log(f"control recreated without its volume: adopted version {again['version']} "
        f"({again['scheme']['name']}) from the nodes; GET /v1/network unchanged")

    # the same certificate in a container of the image, started as node 5: the node checks
    # its own files first and refuses in one line (exit 2), before it opens a session
    image = os.environ["DIFFUSION_SERVICE_IMAGE"]
    conf = os.path.abspath("config/docker")
    started = time.time()
    r = subprocess.run(["docker", "run", "--rm", "--network", f"{PROJECT}_default",
                        "-v", f"{PROJECT}_certs-node-3:/certs/node-5:ro",
                        "-v", f"{conf}:/etc/diffusion:ro", image,
                        "node", "--config", "/etc/diffusion/network.toml", "--id", "5"],
                       capture_output=True, text=True, timeout=60)
    took = time.time() - started
    err = r.stderr.strip().splitlines()
    if r.returncode != 2 or not err or "node-3" not in err[-1] or took > 10:
        sys.exit(f"node 5 with node-3's certificate: exit {r.returncode} in {took:.1f} s: {err}")
    log(f"a container with node-3's certificate as node 5: exit 2 in {took:.1f} s: {err[-1][:160]}")

    # a stopped node: the others go on; started again it comes back resynced
    dc("stop", "-t", "15", "node4")
    wait("node 4 gone", lambda: not live()[3].get("alive"), 60)
    others = [1, 2, 3, 5, 6, 7]
    s0 = [l["seq"] for l in live()]
    time.sleep(5)
    s1 = [l["seq"] for l in live()]
    moved = min(s1[k - 1] - s0[k - 1] for k in others)
    m = network_msd_db([live()[k - 1] for k in others])
    if moved < 300 or m is None or m > -10:
        sys.exit(f"without node 4: the others advanced {moved} iterations in 5 s, MSD {m}")
    log(f"node 4 stopped: the others advanced >= {moved} iterations in 5 s, MSD {m:.2f} dB")
    # how long its neighbours (resilience on) leave it out once it is back: their exclusions
    # over its first 15 s, in seconds at the nodes' rate (no one lies here)
    watch4 = [2, 5, 6]
    e0 = {k: live()[k - 1].get("exclusions", 0) for k in watch4}
    t4 = time.time()
    dc("start", "node4")
    n4 = wait(f"node 4 back on version {running}, resynced, converged", lambda: (
        lambda l: l.get("alive") and l.get("config_version") == running and l.get("resyncs", 0) >= 1
        and l.get("msd") is not None and db(l["msd"]) < -10 and l)(live()[3]), 120)
    log(f"node 4 restarted: version {n4['config_version']}, {n4['resyncs']} resyncs, "
        f"MSD {db(n4['msd']):.2f} dB at its iteration {n4['seq']}")
    time.sleep(max(0.0, t4 + 15 - time.time()))
    e1 = {k: live()[k - 1].get("exclusions", 0) for k in watch4}
    left_out = {k: round((e1[k] - e0[k]) / RATE_HZ, 2) for k in watch4}
    log(f"node 4's neighbours {watch4} left it out for {left_out} s of its first 15 s "
        f"(it starts from their estimates)")
    if max(left_out.values()) > 5.0:
        sys.exit("a restarted honest node was left out for more than 5 s")

    # one node's certificate rotated: renewed in the one-shot's container (the quick start's
    # CA), node 3 restarted on it; /metrics follows
    before = expiries()["node-3"]
    out = dc("run", "--rm", "--no-deps", "certs", "certs", "renew", "--ca-key", "/certs/ca.key",
             "--out", "/certs/node-3", "--within-days", "100000", "--days", "400")
    if "renewed node-3" not in out:
        sys.exit(f"certs renew: {out}")
    t3 = time.time()
    dc("restart", "-t", "15", "node3")
    wait("node 3 back on its renewed certificate", lambda: (
        lambda l, e: l[2].get("alive") and abs(e.get("node-3", 0) - 400) < 1 and l)(
            live(), expiries()), 90)
    m = wait("all 7 converge after the rotation", lambda: converged(range(1, 8), -10.0), 90)
    log(f"node-3's certificate rotated: {before:.1f} -> {expiries()['node-3']:.1f} days to "
        f"expiry, node 3 back after {time.time() - t3:.1f} s, network MSD {m:.2f} dB")

    # a partition: node 5 cut off the network, then reconnected
    net = f"{PROJECT}_default"
    docker("network", "disconnect", net, container("node5"))
    wait("node 5 partitioned away", lambda: not live()[4].get("alive"), 60)
    m = wait("the others converge without node 5",
             lambda: converged([1, 2, 3, 4, 6, 7], -10.0), 60)
    log(f"node 5 partitioned: the others at {m:.2f} dB")
    docker("network", "connect", net, container("node5"))
    n5 = wait(f"node 5 back, on version {running}, converged", lambda: (
        lambda l: l.get("alive") and l.get("config_version") == running and l.get("msd") is not None
        and db(l["msd"]) < -10 and l)(live()[4]), 120)
    m = wait("all 7 converge after healing", lambda: converged(range(1, 8), -10.0), 60)
    log(f"partition healed: node 5 at its iteration {n5['seq']}, {n5['resyncs']} resyncs; "
        f"network MSD {m:.2f} dB")

    routers_and_floods(running)
    running = get("/v1/network")["version"]

    # a compromised node, with the shipped settings (resilience on since version 0, and never
    # patched since): node 3's container replaced by one of the same image and certificate
    # that runs the red-team attack (config/docker/red-team.toml: from its first iteration it
    # broadcasts -w_o through the running scheme's encoder). Its neighbours leave it out, the
    # honest nodes keep converging; an honest node 3 is taken back
    current = get("/v1/network")
    if current["resilience"]["exclude"] != 1:
        sys.exit(f"resilience is not on before the attack: {current}")
    log(f"resilience {current['resilience']} on every container (version {running})")
    honest = [1, 2, 4, 5, 6, 7]
    watchers = [1, 2, 5]  # node 3's neighbours on the paper network
    quiet_six = honest_msd_db(honest, 15)
    log(f"the honest six without an attack: {quiet_six:.2f} dB (every iteration of 15 s)")
    dc("stop", "-t", "15", "node3")
    wait("node 3 gone", lambda: not live()[2].get("alive"), 60)
    liar = f"{PROJECT}-liar"
    docker("run", "-d", "--name", liar, "--network", net,
           "-v", f"{PROJECT}_certs-node-3:/certs/node-3:ro",
           "-v", f"{conf}:/etc/diffusion:ro", image,
           "node", "--config", "/etc/diffusion/red-team.toml", "--id", "3", "--red-team-attack")

    def left_out():
        l = live()
        if not (l[2].get("alive") and l[2].get("config_version") == running):
            return None
        if not all(3 in (l[k - 1].get("excluded") or []) for k in watchers):
            return None
        return converged(honest, -10.0) and l

    l = wait("nodes 1, 2 and 5 leave the liar out, the honest nodes converge", left_out, 120)
    m = network_msd_db([l[k - 1] for k in honest])
    liar_msd = f"{db(l[2]['msd']):.2f} dB" if l[2].get("msd") else "unknown"
    counts = {k: l[k - 1].get("exclusions") for k in watchers}
    log(f"red-team node 3 (falsify): excluded by nodes {watchers} (exclusions {counts}); "
        f"honest network MSD {m:.2f} dB, the liar's own (honest) estimate {liar_msd}")
    time.sleep(3)
    b = live()
    m = network_msd_db([b[k - 1] for k in honest])
    if m is None or m > -10 or not all(3 in (b[k - 1].get("excluded") or []) for k in watchers):
        sys.exit(f"3 s later: honest MSD {m}, excluded {[b[k - 1].get('excluded') for k in watchers]}")
    metrics = metric(request_text("/metrics"), "diffusion_node_exclusions_total")
    if sum(1 for k in watchers if metrics.get(k, 0) > 0) < len(watchers):
        sys.exit(f"/metrics diffusion_node_exclusions_total: {metrics}")
    log(f"3 s later: honest MSD {m:.2f} dB; /metrics diffusion_node_exclusions_total "
        f"{ {k: int(v) for k, v in sorted(metrics.items())} }")
    # past the attack's first seconds (before its neighbours knew it, it pulled them off)
    time.sleep(10)
    attacked_six = honest_msd_db(honest, 15)
    log(f"the honest six under the attack, shipped settings: {attacked_six:.2f} dB against "
        f"{quiet_six:.2f} dB without ({attacked_six - quiet_six:+.2f} dB; every iteration of "
        f"15 s each)")
    if attacked_six > quiet_six + 1.0:
        sys.exit("the attack cost the honest six more than 1 dB with the shipped settings")

    # revoked mid-attack: the neighbours drop node 3 and the routers close the liar's link,
    # then refuse its certificate for as long as it retries
    liar_seq = live()[2]["seq"]
    t0 = time.time()
    status, body = request("PATCH", "/v1/network", {"revoked": ["node-3"]})
    if status != 200 or body.get("outcome", {}).get("revoked") != [3]:
        sys.exit(f"PATCH revoked: {status} {body}")
    answered = time.time() - t0
    revoking = body["version"]
    dropped = {k: log_time(container(f"node{k}"), t0, "neighbour 3 revoked by configuration")
               for k in watchers}
    closed = {r: log_time(container(r), t0, "closed 1 link(s)", required=False) for r in ROUTERS}
    if any(t is None for t in dropped.values()) or all(t is None for t in closed.values()):
        sys.exit(f"after the revocation: nodes {dropped}, routers {closed}")
    log(f"node-3 revoked mid-attack (version {revoking}): PATCH answered after {answered:.2f} s; "
        f"nodes {watchers} dropped it after "
        f"{ {k: round(t, 2) for k, t in dropped.items()} } s; its link closed by "
        f"{ {r: round(t, 2) for r, t in closed.items() if t is not None} } s")
    if max(dropped.values()) > 1.0:
        sys.exit("a neighbour kept node 3 for more than 1 s after its revocation")
    time.sleep(5)
    refused = {r: log_time(container(r), t0, "refused the revoked client certificate `node-3`",
                           required=False) for r in ROUTERS}
    node3 = get("/v1/nodes/3")
    if all(t is None for t in refused.values()) or node3["revoked"] is not True or node3["live"]:
        sys.exit(f"5 s after the revocation: refusals {refused}, node 3 {node3}")
    log(f"the liar keeps retrying with node-3's certificate: refused by the routers "
        f"(first refusal {min(t for t in refused.values() if t is not None):.2f} s after the PATCH); "
        f"control shows node 3 revoked, not alive")
    docker("stop", "-t", "15", liar)
    r = report(liar)
    docker("rm", "-f", liar)
    if not r.get("compromised") or r.get("id") != 3:
        sys.exit(f"the liar's report: {r}")
    log(f"the liar stopped: its report says compromised {r['compromised']} after "
        f"{r['iterations']} iterations")
    status, body = request("PATCH", "/v1/network", {"revoked": []})
    if status != 200 or body["network"]["revoked"]:
        sys.exit(f"PATCH revoked []: {status} {body}")
    running = body["version"]
    log(f"node-3 taken back (version {running}) before an honest node 3 returns")
    dc("start", "node3")
    # its own reports (its iterations count from 1 again), not the liar's last one
    n3 = wait("an honest node 3 back, converged, left out by nobody", lambda: (
        lambda l: l[2].get("alive") and l[2].get("seq", 1e18) < liar_seq
        and l[2].get("config_version") == running
        and l[2].get("msd") is not None and db(l[2]["msd"]) < -10
        and not any(3 in (l[k - 1].get("excluded") or []) for k in watchers) and l[2])(live()), 120)
    log(f"honest node 3 back: MSD {db(n3['msd']):.2f} dB at its iteration {n3['seq']}, "
        f"excluded by nobody")

    # a sensor: node 2 takes its data from the `sensor` service (diffusion feed, as sensor-2)
    # replaying config/docker/sensor/node-2.csv, made from w_o; it converges to it, and its
    # neighbours keep it in (the data agree with what they estimate)
    sensor_env = {"NODE2_CONFIG": "sensor.toml"}
    t2 = time.time()
    synthetic_seq = live()[1]["seq"]
    dc("--profile", "sensor", "up", "-d", "--no-build", "node2", "sensor2", env=sensor_env)
    # the new node 2 (its iterations count from 1 again), on the samples, converged
    n2 = wait("node 2 on the sensor's samples, converged to their target", lambda: (
        lambda l: l[1].get("alive") and 200 < l[1]["seq"] < synthetic_seq
        and l[1].get("msd") is not None and db(l[1]["msd"]) < -15 and l[1])(live()), 120)
    m = wait("the six others converged beside it", lambda: converged(
        [1, 3, 4, 5, 6, 7], -10.0), 60)
    time.sleep(3)
    l = live()
    kept = [k for k in [1, 3, 4] if 2 not in (l[k - 1].get("excluded") or [])]
    sent = [line for line in docker("logs", container("sensor2")).splitlines() +
            subprocess.run(["docker", "logs", container("sensor2")], capture_output=True,
                           text=True).stderr.splitlines() if "samples" in line]
    if not sent:
        sys.exit("the sensor says nothing of its samples")
    log(f"node 2 fed by the sensor: MSD {db(n2['msd']):.2f} dB at its iteration {n2['seq']} "
        f"after {time.time() - t2:.1f} s; the others {m:.2f} dB; kept in by nodes {kept}; "
        f"sensor: {sent[-1][:120]}")
    if len(kept) < 3:
        sys.exit(f"node 2's neighbours left the sensor-fed node out: {l}")
    dc("--profile", "sensor", "stop", "-t", "15", "sensor2", env=sensor_env)
    code = docker("inspect", "-f", "{{.State.ExitCode}}", container("sensor2")).strip()
    s0 = live()[1]["seq"]
    time.sleep(2)
    s1 = live()[1]["seq"]
    if code != "0" or s1 > s0 + 5:
        sys.exit(f"sensor stopped: exit {code}; node 2 went on from {s0} to {s1}")
    log(f"sensor stopped (exit 0): node 2 waits for samples (iteration {s0} -> {s1} in 2 s)")
    dc("--profile", "sensor", "rm", "-f", "sensor2", env=sensor_env)
    dc("up", "-d", "--no-build", "node2")
    wait("node 2 back on its synthetic source, converged", lambda: converged(
        range(1, 8), -10.0), 120)

    # clean stop: every container exits 0 on SIGTERM
    dc("stop", "-t", "20")
    ids = dc("ps", "-q").split()
    codes = {docker("inspect", "-f", "{{.Name}}", i).strip(): docker(
        "inspect", "-f", "{{.State.ExitCode}}", i).strip() for i in ids}
    if any(c != "0" for c in codes.values()):
        sys.exit(f"exit codes on stop: {codes}")
    if len(codes) != len(SERVICES) + 1:
        sys.exit(f"expected {len(SERVICES) + 1} containers (the certs one-shot included), got {codes}")
    log(f"docker-compose stop: {len(codes)} containers exited 0")
    reports = {k: report(container(f"node{k}")) for k in watchers}
    if any(r.get("exclusions", 0) < 1 for r in reports.values()):
        sys.exit(f"the reports of nodes {watchers}: {reports}")
    log(f"reports of nodes {watchers}: exclusions "
        f"{ {k: r['exclusions'] for k, r in reports.items()} }")
    dc("down", "-v", "-t", "20")
    log("down")
    offline_ca()
    generated_deployment()
    compose_hosts.run(sys.modules[__name__])


def generated_deployment():
    """Another size, written by `diffusion deploy compose` from a network file: 20 nodes
    (scenarios/rgg-20.toml) over 2 routers at 50 Hz. Up as it stands, every container healthy,
    converged, and a change applied by all 20."""
    global NODES
    binary = os.environ["DIFFUSION_BIN"]
    work = tempfile.mkdtemp(prefix="dnet-deploy-")
    with open("config/docker/network.toml") as f:
        text = f.read()
    text = (text.replace('network = "paper"', 'network = "rgg20"')
            .replace('scenario = "paper-fig3"',
                     f'scenario = "{os.path.abspath("scenarios/rgg-20.toml")}"')
            .replace("rate_hz = 200.0", "rate_hz = 50.0"))
    source = os.path.join(work, "network.toml")
    with open(source, "w") as f:
        f.write(text)
    out = os.path.join(work, "deploy")
    r = subprocess.run([binary, "deploy", "compose", "--config", source, "--routers", "2",
                        "--out", out], capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"diffusion deploy compose: exit {r.returncode}: {r.stderr}")
    NODES = 20
    services = ["router-a", "router-b", "control", "dashboard"] + [
        f"node{k}" for k in range(1, NODES + 1)]
    os.environ["COMPOSE_FILE"] = os.path.join(out, "docker-compose.yml")
    try:
        t0 = time.time()
        dc("up", "-d", "--no-build")
        fetch_certs()
        wait("generated: 20 nodes alive", lambda: get("/healthz")["nodes_alive"] == NODES, 240)
        wait("generated: every container healthy", lambda: all(
            docker("inspect", "-f", "{{.State.Health.Status}}", container(s)).strip() == "healthy"
            for s in services), 240)
        healthy = time.time() - t0
        m = wait("generated: converged", lambda: converged(range(1, NODES + 1), -10.0), 180)
        status, body = request("PATCH", "/v1/network", {"telemetry_hz": 4})
        if status != 200 or body["outcome"]["applied"] != list(range(1, NODES + 1)):
            sys.exit(f"generated: PATCH {status} {body}")
        log(f"generated by diffusion deploy compose: {NODES} nodes over 2 routers, all "
            f"{len(services)} containers healthy {healthy:.1f} s after up, network MSD "
            f"{m:.2f} dB, a PATCH applied by all {NODES}")
        dc("down", "-v", "-t", "20")
    finally:
        os.environ.pop("COMPOSE_FILE", None)
        NODES = 7
    shutil.rmtree(work, ignore_errors=True)


def offline_ca():
    """The same deployment from identities issued on this host with an offline CA
    (`diffusion certs init`, `certs issue`) and docker-compose.offline-ca.yml: it runs, and
    no container nor volume holds a CA key."""
    global TLS, TOKEN
    binary = os.environ["DIFFUSION_BIN"]
    work = tempfile.mkdtemp(prefix="dnet-offline-ca-")
    ca, ids = os.path.join(work, "ca"), os.path.join(work, "ids")
    net_file = "config/docker/network.toml"

    def run(*args):
        r = subprocess.run([binary, *args], capture_output=True, text=True)
        if r.returncode != 0:
            sys.exit(f"diffusion {' '.join(args)}: exit {r.returncode}: {r.stderr}")
        return r.stdout + r.stderr

    run("certs", "init", "--config", net_file, "--out", ca)
    wanted = ["router-a", "router-b", "control", "dashboard", "sensor-2"] + [
        f"node-{k}" for k in range(1, NODES + 1)]
    for who in wanted:
        run("certs", "issue", "--config", net_file, "--identity", who,
            "--ca-key", os.path.join(ca, "ca.key"), "--out", ids)
    files = ["-f", "docker-compose.yml", "-f", "docker-compose.offline-ca.yml"]
    env = {"IDENTITIES": ids}
    t0 = time.time()
    dc(*files, "up", "-d", "--no-build", env=env)
    TLS = ssl.create_default_context(cafile=os.path.join(ids, "control", "ca.pem"))
    with open(os.path.join(ids, "control", "token")) as f:
        TOKEN = f.read().strip()
    wait("offline CA: 7 nodes alive", lambda: get("/healthz")["nodes_alive"] == NODES, 180)
    wait("offline CA: every container healthy", lambda: all(
        docker("inspect", "-f", "{{.State.Health.Status}}", container(s)).strip() == "healthy"
        for s in SERVICES), 180)
    m = wait("offline CA: converged", lambda: converged(range(1, 8), -10.0), 120)
    status, body = request("PATCH", "/v1/network", {"mu": 0.3})
    if status != 200 or body["outcome"]["applied"] != list(range(1, NODES + 1)):
        sys.exit(f"offline CA: PATCH {status} {body}")
    listed = [l for l in dc(*files, "logs", "--no-color", "certs", env=env).splitlines()
              if "would leave" in l]
    # no CA key on the docker side: every file under /certs of every container, and every
    # volume of the project (read through a created, never started, container)
    keys, looked = [], 0
    cids = dc(*files, "ps", "-aq", env=env).split()
    for cid in cids:
        r = subprocess.run(["docker", "cp", f"{cid}:/certs", "-"], capture_output=True)
        if r.returncode == 0:
            looked += 1
            keys += [n for n in tar_names(r.stdout) if n.endswith("ca.key")]
    volumes = docker("volume", "ls", "-q", "--filter",
                     f"label=com.docker.compose.project={PROJECT}").split()
    image = os.environ["DIFFUSION_SERVICE_IMAGE"]
    for vol in volumes:
        cid = docker("create", "-v", f"{vol}:/v", image, "--help").strip()
        r = subprocess.run(["docker", "cp", f"{cid}:/v", "-"], capture_output=True)
        docker("rm", "-f", cid)
        keys += [f"{vol}:{n}" for n in tar_names(r.stdout) if n.endswith("ca.key")]
    if keys:
        sys.exit(f"offline CA: a CA key on the docker side: {keys}")
    log(f"offline CA: {len(wanted)} identities issued on the host, the deployment healthy and "
        f"converged ({m:.2f} dB) {time.time() - t0:.1f} s after up, a PATCH applied by all 7; "
        f"the one-shot listed {len(listed)} identities; no CA key in {looked} containers' "
        f"/certs nor in {len(volumes)} volumes")
    dc(*files, "down", "-v", "-t", "20", env=env)
    shutil.rmtree(work, ignore_errors=True)


def tar_names(data):
    """The member names of a tar stream (what `docker cp ... -` writes)."""
    try:
        with tarfile.open(fileobj=io.BytesIO(data)) as t:
            return t.getnames()
    except tarfile.TarError:
        return []


if __name__ == "__main__":
    main()
