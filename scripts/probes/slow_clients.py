#!/usr/bin/env python3
"""Probe for defects D1/D2 (docs/reliability.md): what slow and idle clients cost the server.

    python3 scripts/probes/slow_clients.py [--server target/release/lcx-server] [--quick]

Each phase starts its own lcx-server on a temporary database (loopback,
port 0) and prints one line:

- slow-body: CONNS connections each send a POST head announcing a 5,000-byte
  body, then one byte every 100 ms. Server RSS before, at the peak, and 3 s
  after the clients close; how many connections the server closed itself.
- slowloris: CONNS connections each send a request head one byte a second.
  How many are still open after WAIT seconds.
- idle: 2,000 connections that send nothing. How many are still open after
  WAIT seconds.
- lockout: the server under `ulimit -n 1024` with 1,100 idle connections;
  seconds until a fresh client gets 200 from /healthz (or "never" within
  the phase's time).

Every phase is bounded in connections and seconds.
"""

import argparse
import asyncio
import logging
import os
import re
import resource
import subprocess
import tempfile
import time
import urllib.request


def rss_kb(pid):
    with open(f"/proc/{pid}/status") as f:
        return int(re.search(r"VmRSS:\s+(\d+)", f.read()).group(1))


class Server:
    def __init__(self, binary, nofile=None):
        self.dir = tempfile.TemporaryDirectory()

        def limit():
            if nofile:
                resource.setrlimit(resource.RLIMIT_NOFILE, (nofile, nofile))

        self.proc = subprocess.Popen(
            [binary, "--listen", "127.0.0.1:0", "--db", os.path.join(self.dir.name, "db")],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, preexec_fn=limit)
        line = self.proc.stdout.readline()
        m = re.search(r"http://([0-9.]+):(\d+)", line)
        self.host, self.port = m.group(1), int(m.group(2))

    def rss(self):
        return rss_kb(self.proc.pid)

    def close(self):
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self.dir.cleanup()


async def open_conn(s):
    return await asyncio.open_connection(s.host, s.port)


async def is_open(reader, writer):
    """True when the server has not closed the connection (an answer it
    sent before closing, such as a 503, is read past)."""
    try:
        while True:
            data = await asyncio.wait_for(reader.read(65536), timeout=0.05)
            if data == b"":
                return False
    except asyncio.TimeoutError:
        return True
    except (ConnectionError, OSError):
        return False


async def slow_body(s, conns, seconds):
    rss0 = s.rss()
    head = (b"POST /v1/observations HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
            b"Content-Length: 5000\r\n\r\n")
    peers = [await open_conn(s) for _ in range(conns)]
    for _, w in peers:
        w.write(head)
    peak, closed = rss0, set()
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        for i, (_, w) in enumerate(peers):
            if i in closed:
                continue
            try:
                w.write(b"[")
                await w.drain()
            except (ConnectionError, OSError):
                closed.add(i)
        await asyncio.sleep(0.1)
        peak = max(peak, s.rss())
    for i, (r, w) in enumerate(peers):
        if i not in closed and not await is_open(r, w):
            closed.add(i)
        w.close()
    await asyncio.sleep(3)
    return f"slow-body: {conns} connections x {seconds} s at 10 B/s: RSS {rss0} -> peak {peak} -> {s.rss()} kB after; server closed {len(closed)}"


async def slowloris(s, conns, wait):
    head = b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Padding: " + b"a" * 200
    peers = [await open_conn(s) for _ in range(conns)]
    t_end = time.monotonic() + wait
    k = 0
    while time.monotonic() < t_end:
        for _, w in peers:
            try:
                w.write(head[k % len(head):k % len(head) + 1])
            except (ConnectionError, OSError):
                pass
        k += 1
        await asyncio.sleep(1)
    still = sum([await is_open(r, w) for r, w in peers])
    for _, w in peers:
        w.close()
    return f"slowloris: {conns} connections at 1 B/s, {still} still open after {wait} s"


async def idle(s, conns, wait):
    peers = [await open_conn(s) for _ in range(conns)]
    await asyncio.sleep(wait)
    still = sum([await is_open(r, w) for r, w in peers])
    for _, w in peers:
        w.close()
    return f"idle: {conns} silent connections, {still} still open after {wait} s"


def healthz(s):
    try:
        with urllib.request.urlopen(f"http://{s.host}:{s.port}/healthz", timeout=1) as r:
            return r.status
    except Exception as e:  # noqa: BLE001 - any failure is a refusal here
        return type(e).__name__


async def lockout(s, conns, budget):
    peers = []
    for _ in range(conns):
        try:
            peers.append(await asyncio.wait_for(open_conn(s), timeout=1))
        except (ConnectionError, OSError, asyncio.TimeoutError):
            break
    t0 = time.monotonic()
    seen = None
    while time.monotonic() - t0 < budget:
        status = await asyncio.to_thread(healthz, s)
        if status == 200:
            seen = time.monotonic() - t0
            break
        await asyncio.sleep(0.5)
    for _, w in peers:
        w.close()
    when = f"{seen:.1f} s" if seen is not None else f"never within {budget} s"
    return f"lockout: ulimit -n 1024, {len(peers)} idle connections: a fresh /healthz got 200 after {when}"


async def main():
    p = argparse.ArgumentParser()
    p.add_argument("--server", default="target/release/lcx-server")
    p.add_argument("--quick", action="store_true", help="fewer connections and shorter waits")
    p.add_argument("--phase", action="append", help="run only these phases (slow-body, slowloris, idle, lockout)")
    a = p.parse_args()
    # writes to sockets the server closed are expected here
    logging.getLogger("asyncio").setLevel(logging.CRITICAL)
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    resource.setrlimit(resource.RLIMIT_NOFILE, (min(hard, 8192), hard))
    conns, wait = (100, 15) if a.quick else (500, 30)
    phases = [
        ("slow-body", lambda s: slow_body(s, conns, wait), None),
        ("slowloris", lambda s: slowloris(s, conns, wait), None),
        ("idle", lambda s: idle(s, 4 * conns, wait), None),
        ("lockout", lambda s: lockout(s, 1100, wait), 1024),
    ]
    for name, run, nofile in phases:
        if a.phase and name not in a.phase:
            continue
        s = Server(a.server, nofile)
        try:
            print(await run(s), flush=True)
        finally:
            s.close()


if __name__ == "__main__":
    asyncio.run(main())
