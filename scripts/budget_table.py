#!/usr/bin/env python3
"""The budget table of an `lcx bench` results folder: mean 0-, 1- and 2-simplices at 100, 250, 500, 1000 and
1500 observations per condition and policy (from each run's curve.csv), the ticks to the last observation
(summary.json), and every policy's ratio to LCCA at each budget.

    python3 scripts/budget_table.py RESULTS_DIR [--budgets 100,250,500,1000,1500] > table.md

Standard library only. A run that stopped short of a budget counts at its last observation (marked `short`).
"""

import argparse
import csv
import json
import pathlib
import statistics


def read_curve(path):
    with open(path) as f:
        rows = list(csv.DictReader(line for line in f if not line.startswith("#")))
    return [(int(r["c0"]), int(r["c1"]), int(r["c2"])) for r in rows]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", type=pathlib.Path)
    ap.add_argument("--budgets", default="100,250,500,1000,1500")
    a = ap.parse_args()
    budgets = [int(b) for b in a.budgets.split(",")]
    table = {}
    for summary in sorted(a.results.glob("runs/*/*/seed-*/summary.json")):
        run = summary.parent
        cond, policy = run.parent.parent.name, run.parent.name
        curve = read_curve(run / "curve.csv")
        if not curve:
            continue
        s = json.loads(summary.read_text())
        at = [curve[min(b, len(curve)) - 1] for b in budgets]
        entry = table.setdefault((cond, policy), {"at": [], "ticks": [], "short": 0, "preset": s.get("preset")})
        entry["at"].append(at)
        entry["ticks"].append(s["ticks"])
        entry["short"] += len(curve) < budgets[-1]
    conds = sorted({c for c, _ in table})
    for cond in conds:
        pols = sorted(p for c, p in table if c == cond)
        preset = table[(cond, pols[0])]["preset"]
        print(f"\n### {cond} (preset {preset})\n")
        head = "| policy | runs | " + " | ".join(f"c0 @{b}" for b in budgets) + f" | c1 @{budgets[-1]} | c2 @{budgets[-1]} | ticks |"
        print(head)
        print("|" + "---|" * (head.count("|") - 1))
        mean = {}
        for p in pols:
            e = table[(cond, p)]
            m = [[statistics.mean(r[i][d] for r in e["at"]) for d in range(3)] for i in range(len(budgets))]
            mean[p] = (m, statistics.mean(e["ticks"]))
            short = f" ({e['short']} short)" if e["short"] else ""
            print(f"| {p} | {len(e['at'])}{short} | " + " | ".join(f"{v[0]:.0f}" for v in m)
                  + f" | {m[-1][1]:.0f} | {m[-1][2]:.0f} | {mean[p][1]:.0f} |")
        if "lcca" in mean:
            lm, lt = mean["lcca"]
            for p in pols:
                if p == "lcca":
                    continue
                m, t = mean[p]
                print(f"| {p} / lcca | | " + " | ".join(f"{m[i][0] / max(lm[i][0], 1e-9):.2f}" for i in range(len(budgets)))
                      + f" | {m[-1][1] / max(lm[-1][1], 1e-9):.2f} | {m[-1][2] / max(lm[-1][2], 1e-9):.2f} | {t / max(lt, 1e-9):.2f} |")


if __name__ == "__main__":
    main()
