#!/usr/bin/env bash
# The long soak (minutes): `lcx soak` with 4 and with 32 LCCA agents (they
# observe once per route segment, without end) under 30% dropped requests,
# 30% dropped answers, 2-5 ms delays, 5% resets and 5% duplicated requests, the server SIGKILLed and
# restarted 10 times and 3 agents SIGKILLed and replaced, until 20,000
# observations. Release binaries; results (soak.json, soak.md) in
# docs/results/soak-<date>/<agents>-agents/ unless OUT is set.
#
#   scripts/soak.sh            # both
#   AGENTS="4" scripts/soak.sh # one
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked --bins
OUT=${OUT:-docs/results/soak-$(date +%F)}
OBSERVATIONS=${OBSERVATIONS:-20000}
for n in ${AGENTS:-4 32}; do
    dir="$OUT/$n-agents"
    mkdir -p "$dir"
    echo "== lcx soak: $n agents, $OBSERVATIONS observations -> $dir"
    target/release/lcx soak --policy lcca --agents "$n" --observations "$OBSERVATIONS" \
        --server-kills 10 --agent-kills 3 --max-seconds 1200 --out "$dir"
    # keep the report, not the run's database and logs
    find "$dir" -type f ! -name soak.json ! -name soak.md -delete
done
