#!/usr/bin/env python3
"""Probe for defect D5 (docs/reliability.md): does /v1/lcca/plan keep state for every robot id it
is sent, and does planning get slower as the ids pile up?

    python3 scripts/probes/lcca_plan_state.py [--server target/release/lcx-server] [--ids 5000]

Starts its own lcx-server on a temporary database (loopback, port 0), posts
300 observations of a 30 x 10 landmark grid, then asks for plans with IDS
made-up robot ids and prints the median latency of the first and the last
200 plans and the server's RSS before and after.
"""

import argparse
import json
import os
import re
import statistics
import subprocess
import tempfile
import time
import urllib.request


def post(url, body):
    req = urllib.request.Request(url, data=json.dumps(body).encode(), headers={"Content-Type": "application/json"})
    t = time.perf_counter()
    with urllib.request.urlopen(req, timeout=10) as r:
        r.read()
    return time.perf_counter() - t


def rss_kb(pid):
    with open(f"/proc/{pid}/status") as f:
        return int(re.search(r"VmRSS:\s+(\d+)", f.read()).group(1))


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--server", default="target/release/lcx-server")
    p.add_argument("--ids", type=int, default=5000)
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as d:
        proc = subprocess.Popen([a.server, "--listen", "127.0.0.1:0", "--db", os.path.join(d, "db")], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        try:
            line = proc.stdout.readline()
            base = re.search(r"http://[0-9.:]+", line).group(0)
            for seq in range(300):
                x, y = seq % 28, (seq // 28) % 8
                ids = [(y + dy) * 30 + x + dx for dy in range(3) for dx in range(3)]
                post(f"{base}/v1/observations", {"agent": 1, "observations": [{"seq": seq, "landmarks": ids}]})
            rss0 = rss_kb(proc.pid)
            lat = [post(f"{base}/v1/lcca/plan", {"agent": 10_000 + i, "visible": [i % 300]}) for i in range(a.ids)]
            rss1 = rss_kb(proc.pid)
            first, last = statistics.median(lat[:200]) * 1e3, statistics.median(lat[-200:]) * 1e3
            print(f"{a.ids} made-up robot ids: plan p50 first 200 {first:.2f} ms, last 200 {last:.2f} ms (x{last / first:.2f}); RSS {rss0} -> {rss1} kB")
        finally:
            proc.terminate()
            proc.wait(timeout=10)


if __name__ == "__main__":
    main()
