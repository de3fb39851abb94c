#!/usr/bin/env python3
"""Evaluate policies through the real processes: `lcx up` (server + sim + 4 agents, lockstep).

The protocol: 10 seeds, 10 obstacles, p_l = 0, stop at 1500
observations; the figure is the mean 0/1/2-simplex count at 1500
observations (`counts_at_target` of each run's summary.json). A run that
does not reach 1500 observations within --max-seconds is reported with its
final counts and flagged (it is not comparable).

  python train/eval_lcx_up.py --policy lcca --policy models/policy.onnx --seeds 1-10 --out runs/eval-X
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def seeds_arg(s):
    if "-" in s:
        a, b = s.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(x) for x in s.split(",")]


def run_one(lcx, policy, seed, out, a):
    cmd = [lcx, "up", "--policy", policy, "--seed", str(seed), "--obstacles", str(a.obstacles), "--destroy", str(a.destroy),
           "--observations", str(a.observations), "--max-seconds", str(a.max_seconds), "--quiet", "--out", out]
    if a.ticks:
        cmd += ["--ticks", str(a.ticks)]
    if a.stochastic and policy.endswith(".onnx"):
        cmd += ["--stochastic"]
    t0 = time.time()
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    path = os.path.join(out, "summary.json")
    # `lcx up` exits non-zero when it gives up at --max-seconds; its summary is still written
    if not os.path.exists(path):
        return {"policy": policy, "seed": seed, "error": (r.stderr or r.stdout)[-2000:], "rc": r.returncode}
    s = json.load(open(path))
    reached = s["observations"] >= a.observations
    counts = s["counts_at_target"] if reached and s.get("counts_at_target") else s["counts_final"]
    return {"policy": policy, "seed": seed, "stochastic": bool(a.stochastic and policy.endswith(".onnx")), "reached": reached,
            "rc": r.returncode, "observations": s["observations"], "counts": counts,
            "ticks": s["ticks"], "wall_s": round(time.time() - t0, 1)}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", action="append", required=True)
    ap.add_argument("--seeds", type=seeds_arg, default=list(range(1, 11)))
    ap.add_argument("--obstacles", type=int, default=10)
    ap.add_argument("--destroy", type=float, default=0.0)
    ap.add_argument("--observations", type=int, default=1500)
    ap.add_argument("--ticks", type=int)
    ap.add_argument("--stochastic", action="store_true", help="sampled outputs of ONNX policies")
    ap.add_argument("--max-seconds", type=int, default=300)
    ap.add_argument("--out", required=True)
    ap.add_argument("--lcx", default=os.path.join(ROOT, "target", "release", "lcx"))
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    results = []
    for policy in a.policy:
        tag = os.path.basename(policy).replace(".onnx", "")
        for seed in a.seeds:
            r = run_one(a.lcx, policy, seed, os.path.abspath(os.path.join(a.out, f"{tag}-{seed}")), a)
            results.append(r)
            print(json.dumps(r), flush=True)
            with open(os.path.join(a.out, "results.jsonl"), "a") as f:
                f.write(json.dumps(r) + "\n")
    summary = {}
    for policy in a.policy:
        rs = [r for r in results if r["policy"] == policy and "counts" in r]
        if not rs:
            continue
        mean = [sum(r["counts"][k] for r in rs) / len(rs) for k in range(3)]
        summary[policy] = {"runs": len(rs), "reached_target": sum(r["reached"] for r in rs), "mean_counts": [round(x, 1) for x in mean],
                           "mean_ticks": round(sum(r["ticks"] for r in rs) / len(rs))}
    json.dump(summary, open(os.path.join(a.out, "summary.json"), "w"), indent=1)
    print(json.dumps(summary, indent=1))
    return 0 if summary else 1


if __name__ == "__main__":
    sys.exit(main())
