#!/usr/bin/env bash
# Reruns the `lcx bench` command of a results folder under docs/results/
# into a scratch folder and checks the rerun against what the folder
# records of its runs:
#
#   runs.sha256  sha256 of every run's curve.csv (paths relative to the
#                folder: runs/<condition>/<policy>/seed-N/curve.csv), in
#                `sha256sum` format; checked byte for byte with
#                `sha256sum -c`. Folders whose curves were never kept have
#                none.
#   runs.csv     one row per run (condition, policy, seed) with the figures
#                of its summary.json that a lockstep run's seed fixes:
#                counts and tick at the target observation, b0/b1 there,
#                the observations from which the map is in one piece and has
#                the world's holes, the world's holes. Wall times, request
#                and byte counts and everything after the target depend on
#                timing, so summary.json itself is neither hashed nor kept.
#
#   scripts/rebuild-results.sh docs/results/sweep-2026-12-18-budget
#   scripts/rebuild-results.sh --table DIR    # print runs.csv for DIR/runs/
#
# The command is every line of the folder's command.txt that starts with
# `target/release/lcx` (or `./target/release/lcx`), run in order from the
# repository root with its `--out` replaced by the scratch folder (set
# SCRATCH to choose it; it is kept, for a look at the rerun). Needs the
# release binaries (`cargo build --release --locked`). `learned` in a
# command is models/policy.onnx as it is in this checkout, and a policy
# file the command names must exist. Exits 0 when every listed curve and
# every row matches, 1 otherwise.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

# runs.csv of the runs under $1/runs (sorted by condition, policy, seed).
runs_table() {
    python3 - "$1" <<'EOF'
import csv, json, pathlib, sys

root = pathlib.Path(sys.argv[1])
cols = ["condition", "policy", "seed", "c0", "c1", "c2", "ticks_at_target",
        "b0", "b1", "one_piece_from", "holes_match_from", "world_holes"]
rows = []
for path in root.glob("runs/*/*/seed-*/summary.json"):
    s = json.loads(path.read_text())
    topo = s.get("topology") or {}
    betti = topo.get("betti_at_target") or ["", ""]
    cell = lambda v: "" if v is None else v
    c0, c1, c2 = s["counts_at_target"]
    seed = int(path.parent.name.removeprefix("seed-"))
    rows.append([path.parts[-4], path.parts[-3], seed, c0, c1, c2,
                 cell(s.get("ticks_at_target")), betti[0], betti[1],
                 cell(topo.get("connected_from")), cell(topo.get("holes_match_from")),
                 cell((topo.get("world") or {}).get("holes"))])
rows.sort(key=lambda r: (r[0], r[1], r[2]))
out = csv.writer(sys.stdout, lineterminator="\n")
out.writerow(cols)
out.writerows(rows)
EOF
}

if [[ ${1:-} == --table ]]; then
    [[ $# == 2 ]] || { echo "usage: $0 --table DIR" >&2; exit 2; }
    runs_table "$2"
    exit 0
fi
[[ $# == 1 && ${1:-} != -* ]] || { echo "usage: $0 FOLDER | --table DIR" >&2; exit 2; }

FOLDER="$(cd "$1" && pwd)"
[[ -f $FOLDER/command.txt ]] || { echo "$1: no command.txt" >&2; exit 2; }
[[ -f $FOLDER/runs.csv ]] || { echo "$1: no runs.csv to check a rerun against" >&2; exit 2; }
[[ -x $ROOT/target/release/lcx ]] || {
    echo "target/release/lcx is missing: cargo build --release --locked" >&2
    exit 2
}
SCRATCH="${SCRATCH:-$(mktemp -d "${TMPDIR:-/tmp}/lcx-rebuild.XXXXXX")}"
mkdir -p "$SCRATCH"
cd "$ROOT"

ran=0
while IFS= read -r line; do
    [[ $line =~ ^(\./)?target/release/lcx[[:space:]] ]] || continue
    read -ra words <<<"${line#./}"
    args=()
    out_seen=0
    for ((i = 0; i < ${#words[@]}; i++)); do
        word=${words[i]}
        if [[ $word == --out ]]; then
            args+=(--out "$SCRATCH")
            i=$((i + 1))
            out_seen=1
        elif [[ $word == --policies ]]; then
            policies=${words[i + 1]:-}
            IFS=, read -ra names <<<"$policies"
            for name in "${names[@]}"; do
                if [[ $name == */* || $name == *.onnx ]] && [[ ! -f $name ]]; then
                    echo "policy file $name is not in this checkout: these runs cannot be rebuilt" >&2
                    exit 1
                fi
            done
            args+=("$word")
        else
            args+=("$word")
        fi
    done
    ((out_seen)) || args+=(--out "$SCRATCH")
    echo "== ${args[*]}"
    "${args[@]}"
    ran=$((ran + 1))
done <"$FOLDER/command.txt"
((ran > 0)) || { echo "$1/command.txt has no target/release/lcx line" >&2; exit 2; }

status=0
if [[ -f $FOLDER/runs.sha256 ]]; then
    echo "== curves: sha256sum -c runs.sha256 ($(wc -l <"$FOLDER/runs.sha256") files)"
    if (cd "$SCRATCH" && sha256sum --quiet -c "$FOLDER/runs.sha256"); then
        echo "every curve.csv is byte-identical"
    else
        status=1
    fi
fi

echo "== runs: the rerun's summary.json figures against runs.csv"
runs_table "$SCRATCH" >"$SCRATCH/runs.csv"
python3 - "$FOLDER/runs.csv" "$SCRATCH/runs.csv" <<'EOF' || status=1
import csv, sys

def load(path):
    with open(path, newline="") as f:
        return {(r["condition"], r["policy"], r["seed"]): r for r in csv.DictReader(f)}

want, got = load(sys.argv[1]), load(sys.argv[2])
missing = [k for k in want if k not in got]
differ = [k for k in want if k in got and got[k] != want[k]]
name = lambda k: f"{k[0]}/{k[1]}/seed-{k[2]}"
for k in missing:
    print("missing from the rerun:", name(k))
for k in differ:
    changed = [c for c in want[k] if want[k][c] != got[k].get(c)]
    print("differs:", name(k), ", ".join(f"{c} {want[k][c]} -> {got[k].get(c)}" for c in changed))
extra = sum(1 for k in got if k not in want)
print(f"{len(want) - len(missing) - len(differ)} of {len(want)} runs identical"
      f" ({extra} more in the rerun, not checked)")
sys.exit(1 if missing or differ else 0)
EOF
echo "rerun kept in $SCRATCH"
exit "$status"
