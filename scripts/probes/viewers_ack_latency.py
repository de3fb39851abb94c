#!/usr/bin/env python3
"""Do open viewers slow the agents? Acknowledgement latency of observation
posts with 0 and with N live streams (/complex/stream) open, measured in one
run on fresh servers taking turns.

    python3 scripts/probes/viewers_ack_latency.py [--server target/release/lcx-server] [--viewers 20] [--posts 600] [--rounds 3]

Four client threads post like four agents (one observation of 3-8
neighbouring landmarks on a 55 x 22 grid per request, `since` = their last
version); each viewer is a `curl -N` process reading the SSE stream from
version 0 into a file (so the viewers' own CPU is small, as a browser's
would be on another machine).
Prints p50/p99 ack latency per setting (median over rounds) and checks
that every viewer reached the server's final version.
"""

import argparse
import json
import os
import random
import re
import statistics
import subprocess
import tempfile
import threading
import time
import urllib.request


def start(server, d):
    proc = subprocess.Popen([server, "--listen", "127.0.0.1:0", "--db", os.path.join(d, "db")], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    return proc, re.search(r"http://[0-9.:]+", proc.stdout.readline()).group(0)


def last_id(path):
    last = 0
    with open(path, errors="replace") as f:
        for line in f:
            if line.startswith("id:"):
                last = int(line[3:])
    return last


def agent(base, agent_id, posts, latencies):
    rng = random.Random(agent_id)
    since = 0
    for seq in range(posts):
        cx, cy = rng.randrange(2, 53), rng.randrange(1, 21)
        ids = sorted({(cy + rng.randint(-1, 1)) * 55 + cx + rng.randint(-2, 2) for _ in range(rng.randint(3, 8))})
        body = json.dumps({"agent": agent_id, "since": since, "observations": [{"seq": seq, "landmarks": ids}]}).encode()
        req = urllib.request.Request(f"{base}/v1/observations", data=body, headers={"Content-Type": "application/json"})
        t = time.perf_counter()
        with urllib.request.urlopen(req, timeout=10) as r:
            ack = json.load(r)
        latencies.append(time.perf_counter() - t)
        since = ack["version"]


def one(server, viewers, posts):
    with tempfile.TemporaryDirectory() as d:
        proc, base = start(server, d)
        try:
            files = [os.path.join(d, f"viewer-{i}.txt") for i in range(viewers)]
            curls = [subprocess.Popen(["curl", "-sN", f"{base}/complex/stream?since=0", "-o", f]) for f in files]
            time.sleep(0.5)
            latencies = []
            agents = [threading.Thread(target=agent, args=(base, a, posts, latencies)) for a in range(4)]
            for a in agents:
                a.start()
            for a in agents:
                a.join()
            with urllib.request.urlopen(f"{base}/healthz") as r:
                final = json.load(r)["version"]
            deadline = time.time() + 20
            while files and min(last_id(f) for f in files) < final and time.time() < deadline:
                time.sleep(0.1)
            caught_up = sum(1 for f in files if last_id(f) >= final)
            for c in curls:
                c.terminate()
                c.wait()
            latencies.sort()
            return latencies[len(latencies) // 2] * 1e3, latencies[int(len(latencies) * 0.99)] * 1e3, caught_up, final
        finally:
            proc.terminate()
            proc.wait(timeout=10)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--server", default="target/release/lcx-server")
    p.add_argument("--viewers", type=int, default=20)
    p.add_argument("--posts", type=int, default=600)
    p.add_argument("--rounds", type=int, default=3)
    a = p.parse_args()
    results = {0: [], a.viewers: []}
    for _ in range(a.rounds):
        for n in (0, a.viewers):
            results[n].append(one(a.server, n, a.posts))
    print(f"ack latency, 4 posting clients x {a.posts} observations, median of {a.rounds} alternating rounds")
    for n, rs in results.items():
        p50 = statistics.median(r[0] for r in rs)
        p99 = statistics.median(r[1] for r in rs)
        caught = min(r[2] for r in rs)
        print(f"{n:>3} viewers: p50 {p50:.2f} ms, p99 {p99:.2f} ms; viewers that reached the final version: {caught} of {n}")
    base = statistics.median(r[0] for r in results[0])
    loaded = statistics.median(r[0] for r in results[a.viewers])
    print(f"p50 with {a.viewers} viewers / without: {loaded / base:.2f}")


if __name__ == "__main__":
    main()
