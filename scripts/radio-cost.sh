#!/usr/bin/env bash
# The radio's cost against global comms, side by side in one session: the
# same lockstep world (seed 1, 10 obstacles, shipped policy) run for a fixed
# number of ticks with --comms global, --comms radio (the default radio)
# and --comms radio --radio-range inf (every robot always in reach of every
# other and of the base: the most radio traffic and the server's full
# load), interleaved so the machine's noise falls on all alike. Prints and
# writes a table of wall time per tick and bytes per observation.
#
#   scripts/radio-cost.sh OUT [REPEATS] [TICKS] [AGENT_COUNTS]
#
# AGENT_COUNTS defaults to "4 64".
# OUT gets one run folder per run, runs.csv and README.md's table.
# Needs the release binaries (cargo build --release --workspace).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
OUT="${1:?usage: scripts/radio-cost.sh OUT [REPEATS] [TICKS]}"
REPEATS="${2:-3}"
TICKS="${3:-2000}"
AGENT_COUNTS="${4:-4 64}"
ORT_DYLIB_PATH="${ORT_DYLIB_PATH:-$(scripts/setup-python.sh | tail -n 1)}"
export ORT_DYLIB_PATH
mkdir -p "$OUT"
echo "agents,comms,repeat,ticks,wall_s,us_per_tick,base_observations,team_observations,radio_bytes,radio_bytes_per_observation,http_bytes_up" > "$OUT/runs.csv"
for agents in $AGENT_COUNTS; do
    for r in $(seq 1 "$REPEATS"); do
        for comms in global radio radio-inf; do
            case "$comms" in
                radio-inf) flags=(--comms radio --radio-range inf) ;;
                *) flags=(--comms "$comms") ;;
            esac
            dir="$OUT/runs/agents-$agents/$comms-$r"
            rm -rf "$dir"; mkdir -p "$(dirname "$dir")"
            echo "== $(date -u +%H:%M:%S) agents=$agents comms=$comms repeat=$r"
            target/release/lcx up --quiet --seed 1 --policy learned --agents "$agents" \
                --observations 1000000 --ticks "$TICKS" --max-seconds 900 \
                "${flags[@]}" --out "$dir" > "$dir.log" 2>&1 || { echo "run failed: see $dir.log"; exit 1; }
            python3 - "$dir/summary.json" "$agents" "$comms" "$r" >> "$OUT/runs.csv" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
radio = s.get("radio") or {}
ticks = s["ticks"]
team = radio.get("union_observations", s["observations"])
rb = radio.get("bytes_sent", 0)
print(",".join(str(x) for x in [
    sys.argv[2], sys.argv[3], sys.argv[4], ticks, round(s["wall_s"], 3),
    round(1e6 * s["wall_s"] / max(ticks, 1), 1), s["observations"], team, rb,
    round(rb / max(team, 1), 1), s["bytes_up"]]))
PY
        done
    done
done
python3 - "$OUT" <<'PY'
import csv, statistics, sys, pathlib
out = pathlib.Path(sys.argv[1])
rows = list(csv.DictReader(open(out / "runs.csv")))
lines = ["| agents | comms | runs | us/tick (median) | over global | radio bytes per team observation | HTTP bytes up per base observation |",
         "|---|---|---|---|---|---|---|"]
med = statistics.median
for agents in sorted({r["agents"] for r in rows}, key=int):
    of = lambda c: [r for r in rows if r["agents"] == agents and r["comms"] == c]
    g = of("global")
    if not g:
        continue
    gm = med(float(r["us_per_tick"]) for r in g)
    for comms in ("global", "radio", "radio-inf"):
        d = of(comms)
        if not d:
            continue
        dm = med(float(r["us_per_tick"]) for r in d)
        rbo = med(float(r["radio_bytes_per_observation"]) for r in d)
        hbo = med(float(r["http_bytes_up"]) / max(float(r["base_observations"]), 1) for r in d)
        lines.append(f"| {agents} | {comms} | {len(d)} | {dm:.0f} | {dm / gm:.2f} | {rbo:.0f} | {hbo:.0f} |")
table = "\n".join(lines)
print(table)
(out / "table.md").write_text(table + "\n")
PY
