"""The paper network over two hosts, written by `diffusion deploy compose --hosts`, run on this
machine two ways (called by compose_test.py, whose helpers it uses through `ct`):

- per-host compose files: each host's directory brought up as its own compose project (its
  own network, as on another machine), the routers reached at this machine's address; every
  container mounts its own identity from its host's bundle only; one host lost and back;
- the swarm stack: a single-node swarm (`docker swarm init`, labels for both hosts,
  `docker stack deploy`), every service placed, identities as secrets, no bind mount; the
  swarm is left at the end (`docker swarm leave --force`) when this test made it.

Each converges and applies a PATCH on all 7 nodes."""
import json
import os
import shutil
import socket
import ssl
import subprocess
import sys
import tempfile
import time

NODES = 7


def machine_address():
    """This machine's address on its LAN (what another host would use): the source address of
    a route out (no packet is sent)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.connect(("192.0.2.1", 9))
        return s.getsockname()[0]
    finally:
        s.close()


def generate(ct, work):
    binary = os.environ["DIFFUSION_BIN"]
    addr = machine_address()
    out = os.path.join(work, "deploy")
    r = subprocess.run([binary, "deploy", "compose", "--config", "config/docker/network.toml",
                        "--hosts", f"alpha={addr},beta={addr}", "--out", out],
                       capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"diffusion deploy compose --hosts: exit {r.returncode}: {r.stderr}")
    ct.log(f"deploy compose --hosts alpha={addr},beta={addr}: {r.stderr.strip().splitlines()[1:3]}")
    return out, addr


def use_control(ct, out):
    """The API's CA and token, from control's identity in alpha's bundle (as the operator
    has them)."""
    ids = os.path.join(out, "hosts", "alpha", "identities", "control")
    ct.TLS = ssl.create_default_context(cafile=os.path.join(ids, "ca.pem"))
    with open(os.path.join(ids, "token")) as f:
        ct.TOKEN = f.read().strip()


def converge_and_patch(ct, what, body):
    ct.wait(f"{what}: 7 nodes alive", lambda: ct.get("/healthz")["nodes_alive"] == NODES, 240)
    m = ct.wait(f"{what}: converged", lambda: ct.converged(range(1, NODES + 1), -10.0), 180)
    status, reply = ct.request("PATCH", "/v1/network", body)
    if status != 200 or reply["outcome"]["applied"] != list(range(1, NODES + 1)):
        sys.exit(f"{what}: PATCH {status} {reply}")
    return m


def compose(project, host_dir, *args, check=True):
    r = subprocess.run(["docker-compose", "-p", project, "-f",
                        os.path.join(host_dir, "docker-compose.yml"), *args],
                       capture_output=True, text=True)
    if check and r.returncode != 0:
        sys.exit(f"docker-compose -p {project} {' '.join(args)}: {r.stderr}")
    return r.stdout


def per_host(ct, out):
    hosts = {h: os.path.join(out, "hosts", h) for h in ["alpha", "beta"]}
    projects = {h: f"{ct.PROJECT}{h}" for h in hosts}
    try:
        t0 = time.time()
        for h, d in hosts.items():
            compose(projects[h], d, "up", "-d", "--no-build")
        use_control(ct, out)
        m = converge_and_patch(ct, "per-host", {"telemetry_hz": 4})
        up = time.time() - t0
        # every container mounts its own identity, from its own host's bundle, and no other
        mounts = 0
        for h, d in hosts.items():
            own = os.path.realpath(os.path.join(d, "identities"))
            for cid in compose(projects[h], d, "ps", "-q").split():
                info = json.loads(ct.docker("inspect", cid))[0]
                certs = [x for x in info["Mounts"] if x["Destination"].startswith("/certs")]
                if len(certs) != 1 or not os.path.realpath(certs[0]["Source"]).startswith(own):
                    sys.exit(f"per-host: {info['Name']} on {h} mounts {certs}")
                mounts += 1
        # host beta lost (every container of it stopped), then back
        beta = compose(projects["beta"], hosts["beta"], "ps", "-q").split()
        t1 = time.time()
        compose(projects["beta"], hosts["beta"], "stop", "-t", "10")
        ct.wait("per-host: beta's nodes gone, alpha's 4 alive",
                lambda: sum(1 for x in ct.live() if x.get("alive")) == 4, 60)
        gone = time.time() - t1
        # alpha's nodes iterate on without beta (their iterations advance)
        before = {k: x["seq"] for k, x in enumerate(ct.live(), 1) if x.get("alive")}
        time.sleep(3)
        after = {k: x["seq"] for k, x in enumerate(ct.live(), 1) if x.get("alive")}
        if sorted(before) != [1, 3, 5, 7] or any(after.get(k, 0) <= s for k, s in before.items()):
            sys.exit(f"per-host: without beta, alpha's nodes {before} -> {after}")
        t2 = time.time()
        compose(projects["beta"], hosts["beta"], "start")
        # back: beta's nodes report again (iterations past those before the stop) and the 7
        # are converged
        last = {k: x.get("seq", 0) for k, x in enumerate(ct.live(), 1) if k % 2 == 0}
        ct.wait("per-host: beta back, 7 alive and converged", lambda: all(
            x.get("alive") and (k % 2 or x.get("seq", 0) != last[k])
            for k, x in enumerate(ct.live(), 1)) and ct.converged(range(1, NODES + 1), -10.0),
            120)
        back = time.time() - t2
        rates = {k: (after[k] - before[k]) / 3.0 for k in before}
        ct.log(f"per-host compose files: alpha and beta as two projects, 7 converged "
               f"({m:.2f} dB) {up:.1f} s after up, a PATCH applied by all 7; {mounts} "
               f"containers each mount only their own identity from their host's bundle; "
               f"beta's {len(beta)} containers stopped (docker-compose stop): its nodes gone from control "
               f"{gone:.1f} s after the stop began, alpha's 4 iterating on at {min(rates.values()):.0f}-"
               f"{max(rates.values()):.0f} it/s; beta started: its nodes reporting and the 7 "
               f"converged {back:.1f} s after the start began")
    finally:
        for h, d in hosts.items():
            compose(projects[h], d, "down", "-v", "-t", "20", check=False)


def swarm(ct, out):
    state = ct.docker("info", "-f", "{{.Swarm.LocalNodeState}}").strip()
    ours = state != "active"
    stack = f"{ct.PROJECT}stack"
    if ours:
        ct.docker("swarm", "init", "--advertise-addr", "127.0.0.1")
        marker = os.environ.get("SWARM_MARKER")
        if marker:
            open(marker, "w").close()
    try:
        node = ct.docker("info", "-f", "{{.Swarm.NodeID}}").strip()
        ct.docker("node", "update", "--label-add", "diffusion.host.alpha=true",
                  "--label-add", "diffusion.host.beta=true", node)
        t0 = time.time()
        r = subprocess.run(["docker", "stack", "deploy", "--resolve-image", "never", "-c",
                            "stack.yml", stack], cwd=out, capture_output=True, text=True)
        if r.returncode != 0:
            sys.exit(f"docker stack deploy: {r.stderr}")
        services = ct.docker("stack", "services", "--format", "{{.Name}}", stack).split()
        use_control(ct, out)
        m = converge_and_patch(ct, "swarm", {"mu": 0.3})
        ct.wait("swarm: every service 1/1", lambda: all(
            x.split()[1] == "1/1" for x in ct.docker(
                "stack", "services", "--format", "{{.Name}} {{.Replicas}}", stack).splitlines()),
            120)
        up = time.time() - t0
        # no bind mount, identities as secrets, each task holding its own identity only
        secrets, looked = 0, 0
        for name in services:
            spec = json.loads(ct.docker("service", "inspect", name))[0]["Spec"]
            c = spec["TaskTemplate"]["ContainerSpec"]
            binds = [x for x in c.get("Mounts", []) if x.get("Type") != "volume"]
            if binds:
                sys.exit(f"swarm: {name} bind-mounts {binds}")
            secrets += len(c.get("Secrets", []))
            constraints = spec["TaskTemplate"]["Placement"]["Constraints"]
            if not any(x.startswith("node.labels.diffusion.host.") for x in constraints):
                sys.exit(f"swarm: {name} has no host constraint: {constraints}")
        for cid in ct.docker("ps", "-q", "--filter",
                             f"label=com.docker.stack.namespace={stack}").split():
            r = subprocess.run(["docker", "cp", f"{cid}:/certs", "-"], capture_output=True)
            names = {n.split("/")[1] for n in ct.tar_names(r.stdout) if n.count("/") >= 1}
            if len(names) != 1:
                sys.exit(f"swarm: container {cid} holds the identities {names}")
            looked += 1
        ct.log(f"swarm stack on a single-node swarm: {len(services)} services placed by host "
               f"labels, 7 converged ({m:.2f} dB) and all 1/1 {up:.1f} s after deploy, a PATCH "
               f"applied by all 7; {secrets} secrets, no bind mount; each of {looked} "
               f"containers holds one identity")
    finally:
        subprocess.run(["docker", "stack", "rm", stack], capture_output=True)
        # the stack's containers gone before the swarm is left
        deadline = time.time() + 60
        while time.time() < deadline and ct.docker(
                "ps", "-aq", "--filter", f"label=com.docker.stack.namespace={stack}",
                check=False).strip():
            time.sleep(1)
        subprocess.run(["docker", "volume", "rm", f"{stack}_control-state"], capture_output=True)
        if ours:
            subprocess.run(["docker", "swarm", "leave", "--force"], capture_output=True)
            subprocess.run(["docker", "network", "rm", "docker_gwbridge"], capture_output=True)
            marker = os.environ.get("SWARM_MARKER")
            if marker and os.path.exists(marker):
                os.remove(marker)
            ct.log("docker swarm leave --force")


def run(ct):
    work = tempfile.mkdtemp(prefix="dnet-hosts-")
    try:
        out, _ = generate(ct, work)
        per_host(ct, out)
        swarm(ct, out)
    finally:
        ct.TLS, ct.TOKEN = None, None
        shutil.rmtree(work, ignore_errors=True)
