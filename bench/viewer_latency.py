#!/usr/bin/env python3
"""Live latency and frame rate of the dashboard in rerun's *web* viewer, in headless Chromium.

For each network (default: ``frontier-rgg``, 100 nodes, then ``paper-fig3``, 7 nodes, as the
baseline, then ``frontier-rgg`` again with the dashboard's ``--every-point``: every node's every
point, as before the large-network thinning, ``Policy::for_nodes``) this script starts ``BIN run --scenario S --rate-hz HZ --serve --no-api`` (the nodes,
the dashboard and the web viewer served from that one process), opens the printed viewer URL
in a headless Chromium driven over the Chrome DevTools Protocol (``websocket-client``), waits
until the viewer holds data, lets it warm up (``--warmup`` s), measures for ``--seconds`` s, and
stops both. Chromium renders with software GL: rerun's WebGL 2 backend (``?renderer=webgl``) on
ANGLE + SwiftShader (``CHROMIUM_FLAGS``; headless Chromium 156 falls back to it by itself, the
flags make it explicit), as there is no GPU; rerun then warns "Software rasterizer".

How the viewer's state is read. The served ``index.html`` creates rerun's ``WebHandle``
(crates/viewer/re_viewer/src/web.rs) in a local variable (its ``window._handle`` is set from the
resolved value of ``start()``, which is ``undefined``), so a script injected before the page
loads (``Page.addScriptToEvaluateOnNewDocument``) wraps ``wasm_bindgen.WebHandle.prototype.start``
to keep ``this``. The page then calls the handle's own methods:
``get_active_recording_id()``, ``get_timeline_time_range(rec, "wall_time").max`` (the newest
``wall_time`` in the viewer's store; the dashboard stamps every row with its clock when it logs
it, in ns since the Unix epoch), ``get_active_timeline(rec)`` and ``get_time_for_timeline`` (the
time cursor, to check that the viewer follows live: cursor == newest time of the active
timeline). Browser and dashboard run on the same machine, so they share the clock.

What is reported, per network, over the measurement window:

* **staleness** (the main figure): every ``--sample-ms`` ms (250) the page computes
  ``Date.now()/1000 - newest wall_time held``: how old the newest row the viewer has is. It is
  an upper bound on the delivery latency of the newest row, since it also counts the time since
  the dashboard last logged anything (rows are logged as telemetry arrives: each node reports
  twice a second by default, so ~200 reports/s at 100 nodes, ~14/s at 7 nodes). Its
  **growth** (least-squares slope over the window, ms per s) tells whether the viewer keeps up:
  it takes in received messages for at most ~10 ms per frame (``receive_messages`` in
  re_viewer's app/logic.rs), so at a few frames per second a busy stream queues up in the page
  and the staleness keeps growing; the newest ``iteration`` the viewer holds is printed beside
  the network's own (its last progress line) at the end of the window;
* **arrival latency**: ``window.requestAnimationFrame`` is wrapped, so right after each frame of
  the viewer (eframe paints in rAF callbacks; the viewer ingests received messages at the start
  of a frame) the page reads the newest ``wall_time`` again; whenever it grew, ``end of that
  frame - new newest wall_time`` is one sample: the time from logging the newest row of a batch
  to the end of the viewer frame that took it in (so it includes transport, decoding and the
  wait for a frame, at frame resolution; older rows of the same batch waited longer);
* **fps**: the page's ``requestAnimationFrame`` rate (a callback loop of its own: what the
  browser's main thread managed to deliver, 60 at most) and the viewer's own frames per
  second (eframe's rAF callbacks run);
* **CPU**: % of one core over the window, from ``/proc/<pid>/stat`` of the Chromium processes
  (by ``--type``: browser, renderer, gpu-process, utility) and of the ``diffusion run`` process;
* **following**: the share of samples whose time cursor stood at the newest time of the active
  timeline (the viewer following live).

A PNG screenshot of the first network's dashboard (``--screenshot``) is taken after its window.
Exit status: 0 when every network was measured, 1 when the viewer never showed data (or the
page panicked, or a process died), 2 on bad arguments or a missing program.

Usage: ``pip install -r bench/requirements-viewer.txt; apt-get install chromium;
python3 bench/viewer_latency.py [--bin target/release/diffusion] [--seconds 60] [--warmup 30]``
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import re
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

try:
    import websocket  # websocket-client
except ImportError:  # pragma: no cover - reported in main()
    websocket = None

REPO = Path(__file__).resolve().parent.parent
WALL_TIME = "wall_time"
# rerun's analytics and welcome-screen examples fetch from the internet, which is not reachable here
CONSOLE_NOISE = ("ERR_NAME_NOT_RESOLVED", "Failed to fetch", "Unhandled egui viewport command")
SCENARIO_NODES = {"frontier-rgg": 100, "paper-fig3": 7}

# Software rendering in headless Chromium: WebGL 2 through ANGLE on SwiftShader (Vulkan-free).
CHROMIUM_FLAGS = [
    "--headless=new",
    "--no-sandbox",
    "--no-first-run",
    "--no-default-browser-check",
    "--disable-extensions",
    "--disable-dev-shm-usage",
    "--hide-scrollbars",
    "--mute-audio",
    # render in software: ANGLE on SwiftShader, even though there is no GPU
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
    # a headless page is never "hidden": keep timers and frames at full rate
    "--disable-background-timer-throttling",
    "--disable-renderer-backgrounding",
    "--disable-backgrounding-occluded-windows",
    "--disable-features=CalculateNativeWinOcclusion",
]

# Injected before any script of the page runs.
HOOK_JS = r"""
(() => {
  if (window.__bench) return;
  const B = window.__bench = {
    handle: null, rid: null, errors: [],
    rafFrames: 0, viewerFrames: 0, measuring: false,
    samples: [], arrivals: [], lastMax: null, sampleTimer: null,
  };
  const now = () => Date.now() / 1000;  // the system clock, as the dashboard's wall_time
  const toSec = (v) => (v == null ? null : (v > 1e12 ? v / 1e9 : v));  // TimestampNs -> s
  B.now = now;
  B.newest = () => {
    if (!B.handle) return null;
    try {
      if (!B.rid) B.rid = B.handle.get_active_recording_id() || null;
      if (!B.rid) return null;
      const r = B.handle.get_timeline_time_range(B.rid, "wall_time");
      return r ? toSec(r.max) : null;
    } catch (e) { B.errors.push(String(e)); return null; }
  };
  B.newestIteration = () => {
    if (!B.handle || !B.rid) return null;
    try { const r = B.handle.get_timeline_time_range(B.rid, "iteration"); return r ? r.max : null; }
    catch (e) { return null; }
  };
  B.cursor = () => {
    if (!B.handle || !B.rid) return null;
    try {
      const tl = B.handle.get_active_timeline(B.rid);
      if (!tl) return null;
      const t = B.handle.get_time_for_timeline(B.rid, tl);
      const r = B.handle.get_timeline_time_range(B.rid, tl);
      return { timeline: tl, time: t == null ? null : t, max: r ? r.max : null };
    } catch (e) { B.errors.push(String(e)); return null; }
  };
  function hook() {
    try {
      if (typeof wasm_bindgen === "undefined" || !wasm_bindgen.WebHandle) return false;
      const proto = wasm_bindgen.WebHandle.prototype;
      if (!proto.__benchHooked) {
        const start = proto.start;
        proto.start = function (...args) { B.handle = this; return start.apply(this, args); };
        proto.__benchHooked = true;
      }
      return true;
    } catch (e) { B.errors.push("hook: " + e); return false; }
  }
  const iv = setInterval(() => { if (hook()) clearInterval(iv); }, 2);
  document.addEventListener("DOMContentLoaded", hook);
  // eframe schedules its frames with window.requestAnimationFrame: run a check after each.
  const raf = window.requestAnimationFrame.bind(window);
  window.requestAnimationFrame = function (cb) {
    return raf((ts) => {
      try { cb(ts); } finally {
        if (B.measuring) {
          B.viewerFrames++;
          const m = B.newest();
          if (m != null && (B.lastMax == null || m > B.lastMax)) {
            if (B.lastMax != null) B.arrivals.push(now() - m);
            B.lastMax = m;
          }
        }
      }
    });
  };
  // the page's own frame counter (not wrapped)
  const tick = () => { if (B.measuring) B.rafFrames++; raf(tick); };
  raf(tick);
  B.begin = (periodMs) => {
    B.samples = []; B.arrivals = []; B.rafFrames = 0; B.viewerFrames = 0;
    B.lastMax = B.newest(); B.t0 = now(); B.measuring = true;
    B.sampleTimer = setInterval(() => {
      const t = now(), m = B.newest(), c = B.cursor();
      B.samples.push({ t: t, newest: m, stale: m == null ? null : t - m,
                       following: c && c.time != null && c.max != null ? c.time >= c.max : null,
                       timeline: c ? c.timeline : null });
    }, periodMs);
  };
  B.end = () => {
    B.measuring = false; clearInterval(B.sampleTimer);
    return { seconds: now() - B.t0, samples: B.samples, arrivals: B.arrivals,
             iteration: B.newestIteration(), viewport: [innerWidth, innerHeight],
             rafFrames: B.rafFrames, viewerFrames: B.viewerFrames, errors: B.errors.slice(0, 20) };
  };
  B.status = () => {
    const h = B.handle;
    let panicked = false, panic = null;
    try { if (h) { panicked = h.has_panicked(); panic = panicked ? h.panic_message() : null; } }
    catch (e) {}
    return { hooked: typeof wasm_bindgen !== "undefined" && !!wasm_bindgen.WebHandle,
             handle: !!h, rid: B.rid, newest: B.newest(), now: now(), panicked: panicked,
             panic: panic, cursor: B.cursor(), text: document.body ? document.body.innerText.slice(0, 300) : "" };
  };
})();
"""


class BenchError(Exception):
    """A step failed; the message says which and why."""


def log(msg: str) -> None:
    print(f"[viewer_latency {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ---------------------------------------------------------------------------------------------
# A minimal Chrome DevTools Protocol client


class Cdp:
    """One page target: synchronous calls, events collected by a reader thread."""

    def __init__(self, ws_url: str):
        self.ws = websocket.create_connection(ws_url, timeout=60, suppress_origin=True,
                                              enable_multithread=True)
        self.next_id = 0
        self.lock = threading.Lock()
        self.pending: dict[int, dict] = {}
        self.cond = threading.Condition()
        self.console: list[str] = []
        self.closed = False
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self) -> None:
        while not self.closed:
            try:
                raw = self.ws.recv()
            except Exception:  # closed
                break
            if not raw:
                continue
            msg = json.loads(raw)
            if "id" in msg:
                with self.cond:
                    self.pending[msg["id"]] = msg
                    self.cond.notify_all()
            else:
                self._event(msg.get("method", ""), msg.get("params", {}))
        with self.cond:
            self.closed = True
            self.cond.notify_all()

    def _event(self, method: str, params: dict) -> None:
        if method == "Runtime.consoleAPICalled":
            text = " ".join(str(a.get("value", a.get("description", ""))) for a in params.get("args", []))
            self.console.append(f"console.{params.get('type')}: {text}")
        elif method == "Runtime.exceptionThrown":
            d = params.get("exceptionDetails", {})
            self.console.append("exception: " + str(d.get("exception", {}).get("description", d.get("text"))))
        elif method == "Log.entryAdded":
            e = params.get("entry", {})
            self.console.append(f"log.{e.get('level')}: {e.get('text')}")

    def call(self, method: str, timeout: float = 60, **params):
        with self.lock:
            self.next_id += 1
            cid = self.next_id
            self.ws.send(json.dumps({"id": cid, "method": method, "params": params}))
        deadline = time.monotonic() + timeout
        with self.cond:
            while cid not in self.pending:
                left = deadline - time.monotonic()
                if self.closed or left <= 0:
                    raise BenchError(f"CDP {method}: no answer ({'closed' if self.closed else 'timeout'})")
                self.cond.wait(left)
            msg = self.pending.pop(cid)
        if "error" in msg:
            raise BenchError(f"CDP {method}: {msg['error']}")
        return msg.get("result", {})

    def eval(self, expr: str, timeout: float = 60):
        res = self.call("Runtime.evaluate", timeout=timeout, expression=expr,
                        returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in res:
            raise BenchError(f"page: {expr[:60]}: {res['exceptionDetails'].get('text')} "
                             f"{res['exceptionDetails'].get('exception', {}).get('description', '')}")
        return res.get("result", {}).get("value")

    def close(self) -> None:
        self.closed = True
        try:
            self.ws.close()
        except Exception:
            pass


class Browser:
    """A headless Chromium with its own profile and a DevTools port."""

    def __init__(self, chromium: str, flags: list[str], width: int, height: int):
        self.profile = tempfile.mkdtemp(prefix="viewer-latency-chromium-")
        args = [chromium, *flags, f"--window-size={width},{height}",
                f"--user-data-dir={self.profile}", "--remote-debugging-port=0", "about:blank"]
        self.stderr = open(Path(self.profile) / "stderr.log", "w+b")
        self.proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                     stderr=self.stderr, start_new_session=True)
        port_file = Path(self.profile) / "DevToolsActivePort"
        deadline = time.monotonic() + 30
        while not (port_file.exists() and port_file.read_text().strip()):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.stderr.seek(0)
                tail = self.stderr.read().decode(errors="replace")[-2000:]
                self.stop()
                raise BenchError(f"chromium did not start its DevTools server:\n{tail}")
            time.sleep(0.1)
        self.port = int(port_file.read_text().split()[0])
        pages = []
        for _ in range(50):
            with urllib.request.urlopen(f"http://127.0.0.1:{self.port}/json/list", timeout=10) as r:
                pages = [t for t in json.load(r) if t.get("type") == "page"]
            if pages:
                break
            time.sleep(0.1)
        if not pages:
            raise BenchError("chromium has no page target")
        self.cdp = Cdp(pages[0]["webSocketDebuggerUrl"])

    def pids(self) -> dict[int, str]:
        """Chromium's processes (the browser and its descendants) by pid: their --type."""
        children: dict[int, list[int]] = {}
        for d in os.listdir("/proc"):
            if d.isdigit():
                try:
                    stat = Path(f"/proc/{d}/stat").read_text()
                    ppid = int(stat.rsplit(")", 1)[1].split()[1])
                    children.setdefault(ppid, []).append(int(d))
                except (OSError, IndexError, ValueError):
                    pass
        out, todo = {}, [self.proc.pid]
        while todo:
            pid = todo.pop()
            try:
                cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
            except OSError:
                continue
            text = cmd.replace(b"\0", b" ").decode(errors="replace")
            m = re.search(r"--type=(\S+)", text)
            kind = m.group(1) if m else "browser"
            if kind == "utility":
                sub = re.search(r"--utility-sub-type=(\S+)", text)
                kind = "utility:" + (sub.group(1).split(".")[-1] if sub else "?")
            out[pid] = kind
            todo.extend(children.get(pid, []))
        return out

    def stop(self) -> None:
        if getattr(self, "cdp", None):
            self.cdp.close()
        stop_process(self.proc, "chromium", signal.SIGTERM)
        self.stderr.close()
        shutil.rmtree(self.profile, ignore_errors=True)


# ---------------------------------------------------------------------------------------------
# Processes and CPU


def stop_process(proc: subprocess.Popen | None, what: str, sig=signal.SIGINT, grace: float = 15) -> None:
    """Signal the process group we started, then kill it if it lingers."""
    if proc is None or proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, sig)
        proc.wait(grace)
    except subprocess.TimeoutExpired:
        log(f"{what} did not stop in {grace:.0f} s: killing it")
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait(5)
    except ProcessLookupError:
        pass


CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float | None:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime + stime
    except (OSError, IndexError, ValueError):
        return None


def cpu_snapshot(pids: dict[int, str]) -> dict[int, tuple[str, float]]:
    out = {}
    for pid, kind in pids.items():
        s = cpu_seconds(pid)
        if s is not None:
            out[pid] = (kind, s)
    return out


def cpu_percent(before: dict, after: dict, seconds: float) -> dict[str, float]:
    """% of one core per process kind between two snapshots (processes present in both)."""
    acc: dict[str, float] = {}
    for pid, (kind, s1) in after.items():
        if pid in before:
            acc[kind] = acc.get(kind, 0.0) + (s1 - before[pid][1]) / seconds * 100
    return acc


class DiffusionRun:
    """``BIN run --serve`` of one scenario: the network, its dashboard and the web viewer."""

    URL_RE = re.compile(r"dashboard: open (http://\S+)")

    def __init__(self, binary: str, scenario: str, rate_hz: float, iterations: int,
                 extra: list[str]):
        self.log_path = Path(tempfile.mkstemp(prefix=f"viewer-latency-{scenario}-", suffix=".log")[1])
        self.log_file = open(self.log_path, "w+b")
        args = [binary, "run", "--scenario", scenario, "--rate-hz", str(rate_hz),
                "--iterations", str(iterations), "--serve", "--web-port", str(free_port()),
                "--grpc-port", str(free_port()), "--no-api",
                "--zenoh-listen", f"tcp/127.0.0.1:{free_port()}", *extra]
        self.cmd = " ".join(args)
        self.proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=self.log_file,
                                     stderr=subprocess.STDOUT, start_new_session=True)

    def text(self) -> str:
        return self.log_path.read_bytes().decode(errors="replace")

    def wait_url(self, timeout: float = 60) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.URL_RE.search(self.text())
            if m:
                return m.group(1)
            if self.proc.poll() is not None:
                raise BenchError(f"`{self.cmd}` exited with {self.proc.returncode}:\n{self.text()[-2000:]}")
            time.sleep(0.2)
        raise BenchError(f"`{self.cmd}` printed no viewer URL in {timeout:.0f} s:\n{self.text()[-2000:]}")

    def stop(self) -> None:
        stop_process(self.proc, "diffusion run", signal.SIGINT, grace=20)
        self.log_file.close()


# ---------------------------------------------------------------------------------------------
# One measurement


def quantile(values: list[float], q: float) -> float:
    v = sorted(values)
    if not v:
        return float("nan")
    i = q * (len(v) - 1)
    lo = int(i)
    hi = min(lo + 1, len(v) - 1)
    return v[lo] + (v[hi] - v[lo]) * (i - lo)


def measure(args, spec: str, screenshot: str | None) -> dict:
    """One network: ``spec`` is a scenario, or ``scenario+every-point`` (the dashboard's
    ``--every-point``: every point of every node, the policy of a small network, to compare
    with the large network's default thinning in the same run)."""
    name, _, flag = spec.partition("+")
    extra = [f"--{flag}"] if flag else []
    scenario = spec
    nodes = SCENARIO_NODES.get(name, "?")
    total = args.load_timeout + args.warmup + args.seconds + 60
    iterations = int(args.rate_hz * total)
    run = DiffusionRun(args.bin, name, args.rate_hz, iterations, extra)
    browser = None
    try:
        log(f"{scenario}: started `{run.cmd}`")
        url = run.wait_url()
        if args.renderer != "auto":
            url += f"&renderer={args.renderer}"
        log(f"{scenario}: viewer at {url}")
        browser = Browser(args.chromium, CHROMIUM_FLAGS + args.chromium_flag, args.width, args.height)
        cdp = browser.cdp
        for domain in ("Page", "Runtime", "Log"):
            cdp.call(f"{domain}.enable")
        cdp.call("Page.addScriptToEvaluateOnNewDocument", source=HOOK_JS)
        cdp.call("Page.navigate", url=url)
        t_nav = time.monotonic()

        # wait until the viewer holds rows of the wall_time timeline
        status, last_print = {}, 0.0
        while True:
            elapsed = time.monotonic() - t_nav
            if run.proc.poll() is not None:
                raise BenchError(f"{scenario}: `diffusion run` exited with {run.proc.returncode}:\n{run.text()[-1500:]}")
            try:
                status = cdp.eval("window.__bench ? window.__bench.status() : null", timeout=30) or {}
            except BenchError as e:
                status = {"error": str(e)}
            if status.get("panicked"):
                raise BenchError(f"{scenario}: the viewer panicked: {status.get('panic')}")
            if status.get("newest") is not None:
                break
            if elapsed > args.load_timeout:
                if screenshot:
                    save_screenshot(cdp, screenshot)
                shown = [c.splitlines()[0][:200] for c in cdp.console
                         if not c.startswith(("console.debug", "console.log"))
                         and not any(n in c for n in CONSOLE_NOISE)]
                console = "\n  ".join(shown[-15:]) or "(nothing)"
                raise BenchError(
                    f"{scenario}: the viewer showed no data within {args.load_timeout:.0f} s of opening "
                    f"the page (last state: {json.dumps(status)[:400]});\n  browser console:\n  {console}")
            if elapsed - last_print >= 10:
                last_print = elapsed
                log(f"{scenario}: waiting for the viewer ({elapsed:.0f} s): handle={status.get('handle')} "
                    f"recording={status.get('rid')}")
            time.sleep(0.5)
        log(f"{scenario}: the viewer holds data after {time.monotonic() - t_nav:.1f} s "
            f"(active timeline {(status.get('cursor') or {}).get('timeline')}); warming up {args.warmup:.0f} s")
        time.sleep(args.warmup)

        pids = browser.pids()
        pids[run.proc.pid] = "diffusion"
        cpu0, t0 = cpu_snapshot(pids), time.monotonic()
        cdp.eval(f"window.__bench.begin({args.sample_ms})")
        log(f"{scenario}: measuring {args.seconds:.0f} s")
        deadline = t0 + args.seconds
        while time.monotonic() < deadline:
            time.sleep(min(10, max(0, deadline - time.monotonic())))
            if run.proc.poll() is not None:
                raise BenchError(f"{scenario}: `diffusion run` exited during the measurement:\n{run.text()[-1500:]}")
        data = cdp.eval("window.__bench.end()", timeout=120)
        progress = re.findall(r"^iteration (\d+) network MSD", run.text(), re.M)
        network_iteration = int(progress[-1]) if progress else None
        cpu1, wall = cpu_snapshot(pids), time.monotonic() - t0
        cpu = cpu_percent(cpu0, cpu1, wall)
        if screenshot:
            save_screenshot(cdp, screenshot)
            log(f"{scenario}: screenshot saved to {screenshot}")
        if args.verbose:
            for line in cdp.console[-40:]:
                log(f"  {line}")
        stale = [s["stale"] * 1000 for s in data["samples"] if s["stale"] is not None]
        arrivals = [a * 1000 for a in data["arrivals"]]
        following = [s["following"] for s in data["samples"] if s["following"] is not None]
        timelines = sorted({s["timeline"] for s in data["samples"] if s["timeline"]})
        if not stale:
            raise BenchError(f"{scenario}: the viewer held no wall_time during the measurement")
        # growth of the staleness over the window (least squares, ms per s): ~0 when the viewer
        # keeps up, ~1000 when it takes in no new rows at all
        pts = [(s["t"], s["stale"] * 1000) for s in data["samples"] if s["stale"] is not None]
        mt = statistics.fmean(p[0] for p in pts)
        ms = statistics.fmean(p[1] for p in pts)
        var = sum((p[0] - mt) ** 2 for p in pts)
        slope = sum((p[0] - mt) * (p[1] - ms) for p in pts) / var if var > 0 else float("nan")
        errors = sorted({c.splitlines()[0][:200] for c in cdp.console
                         if c.startswith(("console.error", "log.error", "exception"))
                         and not any(n in c for n in CONSOLE_NOISE)})
        log(f"{scenario}: viewport {data['viewport'][0]}x{data['viewport'][1]}; the viewer holds up to "
            f"iteration {data['iteration']}, the network's last progress line says {network_iteration}")
        return {
            "scenario": scenario, "nodes": nodes, "samples": len(stale),
            "stale_median_ms": statistics.median(stale), "stale_p90_ms": quantile(stale, 0.9),
            "stale_max_ms": max(stale),
            "arrival_n": len(arrivals),
            "arrival_median_ms": statistics.median(arrivals) if arrivals else float("nan"),
            "arrival_p90_ms": quantile(arrivals, 0.9), "arrival_max_ms": max(arrivals, default=float("nan")),
            "raf_fps": data["rafFrames"] / data["seconds"], "viewer_fps": data["viewerFrames"] / data["seconds"],
            "following": (sum(following) / len(following)) if following else float("nan"),
            "stale_growth_ms_per_s": slope,
            "viewer_iteration": data["iteration"], "network_iteration": network_iteration,
            "viewport": data["viewport"],
            "timelines": timelines, "cpu": cpu, "page_errors": data["errors"],
            "console_errors": errors[:10],
        }
    finally:
        if browser:
            browser.stop()
        run.stop()
        log(f"{scenario}: stopped (`diffusion run` log: {run.log_path})")


def save_screenshot(cdp: Cdp, path: str) -> None:
    shot = cdp.call("Page.captureScreenshot", timeout=120, format="png")
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_bytes(base64.b64decode(shot["data"]))


def default_bin() -> str:
    candidates = []
    if os.environ.get("CARGO_TARGET_DIR"):
        candidates.append(Path(os.environ["CARGO_TARGET_DIR"]) / "release" / "diffusion")
    candidates += [REPO / "target" / "release" / "diffusion",
                   Path("/var/cache/diffusion-net/target/release/diffusion")]
    for c in candidates:
        if c.exists():
            return str(c)
    return str(candidates[0])


def print_table(results: list[dict], rate_hz: float) -> None:
    print()
    print(f"rerun web viewer in headless Chromium (WebGL 2 on SwiftShader), dashboard of "
          f"`diffusion run --rate-hz {rate_hz:g}`")
    print("staleness: browser clock - newest wall_time the viewer holds, sampled; growth: its slope "
          "over the window (0: keeps up, 1000: takes in nothing)")
    print("arrival: end of the viewer frame that took in a newer newest row - that row's wall_time")
    head = (f"{'nodes':>5} {'scenario':<24} {'staleness ms med/p90/max':>24} {'growth':>7} "
            f"{'arrival ms med/p90/max':>22} {'fps page/viewer':>15} {'iter viewer/net':>15}")
    print(head)
    print("-" * len(head))
    for r in results:
        print(f"{r['nodes']:>5} {r['scenario']:<24} "
              f"{r['stale_median_ms']:>8.0f}/{r['stale_p90_ms']:>6.0f}/{r['stale_max_ms']:>6.0f}  "
              f"{r['stale_growth_ms_per_s']:>7.0f} "
              f"{r['arrival_median_ms']:>8.0f}/{r['arrival_p90_ms']:>6.0f}/{r['arrival_max_ms']:>6.0f}  "
              f"{r['raf_fps']:>8.1f}/{r['viewer_fps']:>5.1f}  "
              f"{r['viewer_iteration'] if r['viewer_iteration'] is not None else '-':>7}/"
              f"{r['network_iteration'] if r['network_iteration'] is not None else '-':<7}")
    print()
    print("CPU over the window, % of one core (2 cores = 200 %); following = share of samples whose "
          "time cursor was at the newest time")
    for r in results:
        cpu = r["cpu"]
        parts = [f"{k} {v:.0f}" for k, v in sorted(cpu.items(), key=lambda kv: -kv[1]) if v >= 0.5]
        chromium = sum(v for k, v in cpu.items() if k != "diffusion")
        print(f"{r['nodes']:>5} {r['scenario']:<24} chromium {chromium:.0f} ({', '.join(p for p in parts if not p.startswith('diffusion'))}); "
              f"diffusion run {cpu.get('diffusion', 0):.0f}; following {r['following'] * 100:.0f}% "
              f"({'/'.join(r['timelines'])}); {r['samples']} samples, {r['arrival_n']} arrivals")
    print()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bin", default=default_bin(), help="the diffusion binary (default: %(default)s)")
    ap.add_argument("--chromium", default=shutil.which("chromium") or "/usr/bin/chromium",
                    help="the Chromium executable (default: %(default)s)")
    ap.add_argument("--seconds", type=float, default=60, help="measurement window per network (default 60)")
    ap.add_argument("--warmup", type=float, default=30,
                    help="seconds after the viewer first shows data before measuring (default 30)")
    ap.add_argument("--rate-hz", type=float, default=20, help="iterations per second per node (default 20)")
    ap.add_argument("--scenarios", default="frontier-rgg,paper-fig3,frontier-rgg+every-point",
                    help="comma-separated scenarios, the first one gets the screenshot; "
                         "`S+every-point` runs S with the dashboard's --every-point "
                         "(default %(default)s)")
    ap.add_argument("--sample-ms", type=int, default=250, help="staleness sampling period (default 250)")
    ap.add_argument("--screenshot", default="/tmp/viewer-100.png",
                    help="PNG of the first network's dashboard ('' for none; default %(default)s)")
    ap.add_argument("--renderer", choices=["auto", "webgl", "webgpu"], default="webgl",
                    help="rerun's render backend, the page's ?renderer= (default %(default)s: WebGL 2 on "
                         "SwiftShader; WebGPU on SwiftShader, with --enable-unsafe-webgpu, painted nothing here)")
    ap.add_argument("--chromium-flag", action="append", default=[], metavar="FLAG",
                    help="an extra Chromium flag (repeatable)")
    ap.add_argument("--load-timeout", type=float, default=180,
                    help="seconds to wait for the viewer to show data (default 180)")
    ap.add_argument("--width", type=int, default=1600)
    ap.add_argument("--height", type=int, default=1000)
    ap.add_argument("--json", help="also write the results to this JSON file")
    ap.add_argument("--verbose", action="store_true", help="print the page's console")
    args = ap.parse_args()

    if websocket is None:
        print("error: needs websocket-client (pip install -r bench/requirements-viewer.txt)", file=sys.stderr)
        return 2
    for what, path in (("--bin", args.bin), ("--chromium", args.chromium)):
        if not (os.path.isfile(path) and os.access(path, os.X_OK)):
            print(f"error: {what} {path}: not an executable file", file=sys.stderr)
            return 2

    # Ctrl-C and SIGTERM unwind through the `finally` blocks, which stop what was started
    def on_signal(signum, _frame):
        raise KeyboardInterrupt(f"signal {signum}")
    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)  # also when started with SIGINT ignored (`cmd &` in a script)

    results = []
    try:
        for i, scenario in enumerate(s.strip() for s in args.scenarios.split(",") if s.strip()):
            results.append(measure(args, scenario, args.screenshot if i == 0 else None))
    except BenchError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted: stopped the processes started", file=sys.stderr)
        return 130
    print_table(results, args.rate_hz)
    for r in results:
        if r["page_errors"] or r["console_errors"]:
            print(f"{r['scenario']}: page errors {r['page_errors']} console {r['console_errors']}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
