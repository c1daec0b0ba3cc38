#!/usr/bin/env python3
"""A connection flood from this host against TCP ports of this machine, for the compose test:
per target, IDLE connections that send nothing and STALLED ones that send the first bytes of a
TLS ClientHello and then nothing, every connection the server closes opened again at once
(--churn: every connection is also closed and re-opened as fast as the loop can). Bounded: it
stops after --seconds, or on SIGTERM, and prints one JSON line of what it did.

    python3 .ci/flood.py --target 127.0.0.1:7447 --idle 3000 --stalled 200 --seconds 20

Only loopback targets are accepted: the flood never leaves this machine."""
import argparse
import asyncio
import ipaddress
import json
import signal
import sys
import time

# a TLS handshake record header announcing 512 bytes, and the start of a ClientHello
STALLED_HELLO = bytes([0x16, 0x03, 0x01, 0x02, 0x00, 0x01, 0x00, 0x01, 0xFC])


class Counts:
    def __init__(self):
        self.opened = 0
        self.failed = 0
        self.closed_by_server = 0


async def hold(host, port, count, hello, churn, stop, counts):
    """Keeps `count` connections open to host:port until `stop`; replaces the closed ones."""
    held = []

    async def one():
        try:
            reader, writer = await asyncio.wait_for(asyncio.open_connection(host, port), 2)
        except (OSError, asyncio.TimeoutError):
            counts.failed += 1
            await asyncio.sleep(0.005)
            return
        counts.opened += 1
        if hello:
            try:
                writer.write(STALLED_HELLO)
                await writer.drain()
            except OSError:
                pass
        held.append((reader, writer))

    while not stop.is_set():
        # drop what the server closed (and, churning, the oldest half), then refill
        alive = []
        for reader, writer in held:
            if reader.at_eof() or writer.is_closing():
                counts.closed_by_server += 1
                writer.close()
            else:
                alive.append((reader, writer))
        if churn and alive:
            drop = alive[: max(1, len(alive) // 2)]
            alive = alive[len(drop):]
            for _, writer in drop:
                writer.close()
        held[:] = alive
        missing = count - len(held)
        if missing > 0:
            await asyncio.gather(*(one() for _ in range(min(missing, 256))))
        else:
            try:
                await asyncio.wait_for(stop.wait(), 0.05)
            except asyncio.TimeoutError:
                pass
        # let readers notice EOF
        for reader, _ in held[:64]:
            if not reader.at_eof():
                try:
                    await asyncio.wait_for(reader.read(64), 0.0001)
                except (asyncio.TimeoutError, OSError):
                    pass
    for _, writer in held:
        writer.close()


async def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--target", action="append", required=True, help="HOST:PORT (repeatable)")
    p.add_argument("--idle", type=int, default=3000)
    p.add_argument("--stalled", type=int, default=200)
    p.add_argument("--churn", action="store_true")
    p.add_argument("--seconds", type=float, default=20.0)
    a = p.parse_args()
    targets = []
    for t in a.target:
        host, port = t.rsplit(":", 1)
        if not ipaddress.ip_address(host).is_loopback:
            sys.exit(f"{host}: only loopback targets (the flood stays on this machine)")
        targets.append((host, int(port)))
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for s in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(s, stop.set)
    loop.call_later(a.seconds, stop.set)
    counts = Counts()
    started = time.time()
    tasks = []
    for host, port in targets:
        tasks.append(hold(host, port, a.idle, False, a.churn, stop, counts))
        tasks.append(hold(host, port, a.stalled, True, a.churn, stop, counts))
    await asyncio.gather(*tasks)
    print(json.dumps({"targets": a.target, "seconds": round(time.time() - started, 1),
                      "opened": counts.opened, "failed": counts.failed,
                      "closed_by_server": counts.closed_by_server}), flush=True)


if __name__ == "__main__":
    asyncio.run(main())
