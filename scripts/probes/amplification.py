#!/usr/bin/env python3
"""Probe for defect D3 (docs/reliability.md): how much work and memory one request can cause.

    python3 scripts/probes/amplification.py [--server target/release/lcx-server]

Starts its own lcx-server on a temporary database (loopback, port 0) and
prints one line per probe:

- big observation: one POST of 64 new landmarks (a 43 KB body with padding
  ids): status, answer size, time, RSS before and after.
- parallel deltas: the complex filled to ~395,000 simplices (170
  observations of 24 new landmarks), then 64 parallel `GET
  /complex?since=0`: answer sizes, RSS before and at the peak, and the
  slowest `/healthz` answered meanwhile.
- parallel whole complex: the same with 64 parallel `GET /complex`.
"""

import argparse
import concurrent.futures
import json
import os
import re
import subprocess
import tempfile
import threading
import time
import urllib.error
import urllib.request


def rss_kb(pid):
    with open(f"/proc/{pid}/status") as f:
        return int(re.search(r"VmRSS:\s+(\d+)", f.read()).group(1))


def request(url, body=None, timeout=60):
    data = json.dumps(body).encode() if body is not None else None
    req = urllib.request.Request(url, data=data, headers={"Content-Type": "application/json"})
    t = time.perf_counter()
    try:
        with urllib.request.urlopen(req, timeout=timeout) as r:
            payload = r.read()
            status = r.status
    except urllib.error.HTTPError as e:
        payload = e.read()
        status = e.code
    return status, len(payload), time.perf_counter() - t


class Peak:
    """Samples a process's RSS and the latency of /healthz in the background."""

    def __init__(self, pid, base):
        self.pid, self.base = pid, base
        self.rss, self.health = rss_kb(pid), 0.0
        self.stop = threading.Event()
        self.threads = [threading.Thread(target=self._rss), threading.Thread(target=self._health)]
        for t in self.threads:
            t.start()

    def _rss(self):
        while not self.stop.is_set():
            self.rss = max(self.rss, rss_kb(self.pid))
            time.sleep(0.01)

    def _health(self):
        while not self.stop.is_set():
            _, _, took = request(f"{self.base}/healthz", timeout=30)
            self.health = max(self.health, took)
            time.sleep(0.02)

    def finish(self):
        self.stop.set()
        for t in self.threads:
            t.join()
        return self.rss, self.health


def parallel(base, pid, path, n):
    rss0 = rss_kb(pid)
    peak = Peak(pid, base)
    with concurrent.futures.ThreadPoolExecutor(n) as pool:
        answers = list(pool.map(lambda _: request(f"{base}{path}"), range(n)))
    rss, health = peak.finish()
    statuses = sorted({a[0] for a in answers})
    sizes = [a[1] for a in answers if a[0] == 200]
    biggest = max(sizes) / 1e6 if sizes else 0
    slowest = max(a[2] for a in answers)
    return (f"{n} parallel GET {path}: statuses {statuses}, largest answer {biggest:.2f} MB, "
            f"slowest {slowest:.2f} s; RSS {rss0} -> peak {rss} kB; slowest /healthz meanwhile {health * 1e3:.0f} ms")


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--server", default="target/release/lcx-server")
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as d:
        proc = subprocess.Popen([a.server, "--listen", "127.0.0.1:0", "--db", os.path.join(d, "db")],
                                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        try:
            base = re.search(r"http://[0-9.:]+", proc.stdout.readline()).group(0)
            url = f"{base}/v1/observations"
            # one observation of 64 new landmarks, padded with repeated ids to ~43 KB
            ids = list(range(1_000_000, 1_000_064))
            padded = ids + [ids[0]] * 5200
            rss0 = rss_kb(proc.pid)
            status, size, took = request(url, {"agent": 9, "observations": [{"seq": 0, "landmarks": padded}]})
            body = len(json.dumps({"agent": 9, "observations": [{"seq": 0, "landmarks": padded}]}))
            print(f"big observation: 64 new landmarks in a {body / 1e3:.0f} KB body: status {status}, "
                  f"answer {size / 1e6:.2f} MB in {took:.2f} s; RSS {rss0} -> {rss_kb(proc.pid)} kB", flush=True)
            with urllib.request.urlopen(f"{base}/healthz") as r:
                v0 = json.load(r)["version"]
            for k in range(170):
                ids = list(range(k * 24, k * 24 + 24))
                # since = the version before this observation: each answer holds only its own changes
                since = v0 + k * 2324
                status, _, _ = request(url, {"agent": 1, "since": since, "observations": [{"seq": k, "landmarks": ids}]})
                assert status == 200, status
            for path in ["/complex?since=0", "/complex"]:
                print(parallel(base, proc.pid, path, 64), flush=True)
        finally:
            proc.terminate()
            proc.wait(timeout=10)


if __name__ == "__main__":
    main()
