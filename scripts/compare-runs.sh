#!/usr/bin/env bash
# Runs the same lockstep commands with two builds of the binaries and
# compares what a seed fixes, file by file: `lcx up` (seed 1, the shipped
# policy), a quick `lcx bench` sweep and `lcx soak` (LCCA).
#
#   scripts/compare-runs.sh BASE_BIN_DIR NEW_BIN_DIR OUT_DIR
#
# Each BIN_DIR holds lcx, lcx-server, lcx-sim, lcx-agent and lcx-faults (a
# build of another commit: `git worktree add /tmp/base REV`, build it, copy
# target/release/lcx* out). Byte-identical: up's curve.csv, bench's
# aggregate.csv, summary.md, topology.csv and every run's curve.csv. The
# soaks are not lockstep-exact (kills land by wall time): both must pass
# with nothing lost. Exit 1 on any difference.
set -euo pipefail
[[ $# == 3 ]] || { sed -n '2,13p' "$0"; exit 2; }
BASE="$(cd "$1" && pwd)"; NEW="$(cd "$2" && pwd)"; OUT="$3"
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
export ORT_DYLIB_PATH="${ORT_DYLIB_PATH:-$(scripts/setup-python.sh | tail -n 1)}"
mkdir -p "$OUT"
for side in base new; do
    bin="$BASE"; [[ $side == new ]] && bin="$NEW"
    rm -rf "$OUT/$side"
    echo "== $side: lcx up, lcx bench, lcx soak ($bin)"
    "$bin/lcx" up --quiet --out "$OUT/$side/up" >"$OUT/$side-up.log" 2>&1
    "$bin/lcx" bench --quick --observations 500 --max-ticks 20000 --budgets 100,250 \
        --out "$OUT/$side/bench" >"$OUT/$side-bench.log" 2>&1
    "$bin/lcx" soak --policy lcca --out "$OUT/$side/soak" >"$OUT/$side-soak.log" 2>&1
done
status=0
same() {
    if cmp -s "$OUT/base/$1" "$OUT/new/$1"; then echo "same: $1"; else echo "DIFFERENT: $1"; status=1; fi
}
same up/curve.csv
for f in aggregate.csv summary.md topology.csv; do same "bench/$f"; done
curves=0
while IFS= read -r f; do
    curves=$((curves + 1))
    cmp -s "$OUT/base/bench/$f" "$OUT/new/bench/$f" || { echo "DIFFERENT: bench/$f"; status=1; }
done < <(cd "$OUT/base/bench" && find runs -name curve.csv | sort)
echo "bench runs compared: $curves"
for side in base new; do
    echo "$side soak: $(grep -E 'acknowledged and lost|stored / logged|checks' "$OUT/$side/soak/soak.md" | tr '\n' ' ')"
    grep -q '| acknowledged and lost | 0 |' "$OUT/$side/soak/soak.md" || status=1
    grep -q 'all passed' "$OUT/$side/soak/soak.md" || status=1
done
exit $status
