#!/usr/bin/env python3
"""Turns `lcx up` run folders into the homology test's fixtures.

    python3 scripts/homology_fixtures.py RUN_DIR... [--out train/tests/data/complexes]

Each run folder (from `lcx up --out DIR` or a `lcx bench` sweep) holds
complex.json (the server's `/complex` at the end) and curve.csv (with the
server's b0/b1 per observation). The fixture keeps the simplices and the
server's last b0/b1, gzipped, named after the run's policy, seed and obstacles.
"""

import argparse
import csv
import gzip
import json
import pathlib


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=pathlib.Path)
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("train/tests/data/complexes"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for run in args.runs:
        complex_ = json.loads((run / "complex.json").read_text())
        summary = json.loads((run / "summary.json").read_text())
        with open(run / "curve.csv") as f:
            last = list(csv.DictReader(line for line in f if not line.startswith("#")))[-1]
        world = (summary.get("topology") or {}).get("world", {})
        policy = pathlib.Path(summary["policy"]).stem
        name = f"{policy}-seed{summary['seed']}-obstacles{world.get('obstacles', 'x')}-{summary['observations']}obs.json.gz"
        simplices = [s for dim in ("0", "1", "2") for s in complex_["simplices"][dim]]
        fixture = {
            "source": f"lcx up run {run.name}: policy {policy}, seed {summary['seed']}, {summary['observations']} observations",
            "version": complex_["version"],
            "server_betti": [int(last["b0"]), int(last["b1"])],
            "world": world,
            "simplices": simplices,
        }
        with gzip.open(args.out / name, "wt") as f:
            json.dump(fixture, f, separators=(",", ":"))
        print(f"{args.out / name}: {len(simplices)} simplices, server b0/b1 {fixture['server_betti']}")


if __name__ == "__main__":
    main()
