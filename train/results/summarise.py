#!/usr/bin/env python3
"""Mean and 95% CI (Student t) of the 0/1/2-simplex counts in eval_lcx_up.py results.jsonl files.

  python train/results/summarise.py runs/eval-*/results.jsonl [--ref lcca]   (ratios to the policy whose name contains --ref)
"""
import argparse
import json
import math
from collections import defaultdict

T975 = {2: 12.706, 3: 4.303, 4: 3.182, 5: 2.776, 6: 2.571, 7: 2.447, 8: 2.365, 9: 2.306, 10: 2.262, 11: 2.228, 12: 2.201}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("files", nargs="+")
    ap.add_argument("--ref", default="lcca")
    a = ap.parse_args()
    rows = defaultdict(list)
    for f in a.files:
        for line in open(f):
            r = json.loads(line)
            if "counts" in r:
                rows[(r["policy"], r.get("stochastic", False))].append(r)
    stats = {}
    for key, rs in rows.items():
        n = len(rs)
        out = []
        for k in range(3):
            xs = [r["counts"][k] for r in rs]
            m = sum(xs) / n
            sd = math.sqrt(sum((x - m) ** 2 for x in xs) / (n - 1)) if n > 1 else float("nan")
            out.append((m, T975.get(n, 1.96) * sd / math.sqrt(n) if n > 1 else float("nan")))
        stats[key] = (n, sum(r["reached"] for r in rs), out, sum(r["ticks"] for r in rs) / n, sum(r["wall_s"] for r in rs) / n)
    ref = next((v for k, v in stats.items() if a.ref in k[0]), None)
    print("| policy | mode | runs | reached 1500 | 0-simplices | 1-simplices | 2-simplices | ticks | wall s | ratio to LCCA (0/1/2) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for (p, sto), (n, reached, out, ticks, wall) in stats.items():
        ratio = " / ".join(f"{o[0] / ref[2][k][0]:.2f}" for k, o in enumerate(out)) if ref else "-"
        mode = "-" if not p.endswith(".onnx") else ("stochastic" if sto else "deterministic")
        cells = " | ".join(f"{m:.1f} ± {ci:.1f}" for m, ci in out)
        print(f"| {p} | {mode} | {n} | {reached} | {cells} | {ticks:,.0f} | {wall:.0f} | {ratio} |")


if __name__ == "__main__":
    main()
