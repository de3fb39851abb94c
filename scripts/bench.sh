#!/usr/bin/env bash
# Runs every LCX performance benchmark (release/bench profile) and prints one
# table: figure | unit | target | measured.
#
#   scripts/bench.sh            # full run (10-15 minutes on the shared 2-core machine)
#   scripts/bench.sh --quick    # smoke check: short runs, 300-observation lockstep runs
#   scripts/bench.sh --no-build # skip the build step (binaries must be current)
#
# Steps (each bounded by `timeout`, one progress line per step with elapsed time):
#   1. complex insertions/s           cargo bench -p lcx-proto  --bench complex_insert
#   2. server req/s, p50/p99, 64 cl.  cargo bench -p lcx-server --bench load
#   3. env agent-decisions/s          cargo bench -p lcx-sim    --bench env_throughput -- --secs 5
#   4. lockstep, HTTP and stream     cargo bench -p lcx-sim    --bench lockstep_http -- --secs 5
#   5. policy inference p50/p99       cargo bench -p lcx-agent  --bench inference
#   6. 4-agent 1500-observation runs  target/release/lcx up --policy {lcca,greedy,models/test-policy.onnx --stochastic}
#
# Writes bench/results/<date>-<shortsha>.md and .csv (with -quick for --quick)
# plus the raw logs in bench/results/<date>-<shortsha>.logs/. A failing step is
# recorded in the table (and the exit status is 1); the other steps still run.
set -uo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"

QUICK=0
BUILD=1
for a in "$@"; do
    case "$a" in
        --quick) QUICK=1 ;;
        --no-build) BUILD=0 ;;
        -h|--help) sed -n '2,20p' "$0"; exit 0 ;;
        *) echo "unknown argument: $a (try --help)" >&2; exit 2 ;;
    esac
done

DATE="$(date -u +%Y-%m-%d)"
SHA="$(git rev-parse --short HEAD 2>/dev/null || echo nogit)"
STEM="$DATE-$SHA"
[[ $QUICK == 1 ]] && STEM="$STEM-quick"
RESULTS="$ROOT/bench/results"
LOGS="$RESULTS/$STEM.logs"
rm -rf "$LOGS"
mkdir -p "$LOGS"
TMP="$(mktemp -d -t lcx-bench.XXXXXX)"
trap 'rm -rf "$TMP"' EXIT

PY="$(command -v python3 || true)"
[[ -z "$PY" && -x "$ROOT/.venv/bin/python" ]] && PY="$ROOT/.venv/bin/python"
if [[ -z "$PY" ]]; then echo "error: python3 is needed to parse the results" >&2; exit 1; fi

export NO_COLOR=1 # plain logs
T0=$(date +%s)
elapsed() { local s=$(( $(date +%s) - T0 )); printf '%dm%02ds' $((s / 60)) $((s % 60)); }
loadavg() { cut -d' ' -f1-3 /proc/loadavg; }
say() { printf '[%s +%s] %s\n' "$(date -u +%H:%M:%S)" "$(elapsed)" "$*"; }

# --- machine description --------------------------------------------------
{
    echo "date_utc=$(date -u +%Y-%m-%dT%H:%M:%SZ)"
    echo "commit=$(git rev-parse HEAD 2>/dev/null || echo none)"
    echo "commit_short=$SHA"
    echo "commit_subject=$(git log -1 --format=%s 2>/dev/null | tr -d '\n')"
    echo "dirty_files=$(git status --porcelain 2>/dev/null | grep -vc '^??' || true)"
    echo "quick=$QUICK"
    echo "nproc=$(nproc)"
    echo "cpu_model=$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ *//')"
    echo "mem_total=$(grep -m1 MemTotal /proc/meminfo | awk '{printf "%.1f GiB", $2/1048576}')"
    echo "kernel=$(uname -sr)"
    echo "rustc=$(rustc --version 2>/dev/null)"
    echo "load_before=$(loadavg)"
} > "$LOGS/meta.env"

STEPS="$LOGS/steps.tsv"
printf 'key\tname\trc\tsecs\tload_at_start\tload_at_end\n' > "$STEPS"
FAILED=0
NSTEPS=9
[[ $BUILD == 1 ]] && NSTEPS=10
I=0

# step KEY "description" TIMEOUT_S cmd... : runs cmd with stdout+stderr in
# $LOGS/KEY.log, prints a line when it starts and ends and one a minute in
# between.
step() {
    local key="$1" name="$2" limit="$3"
    shift 3
    I=$((I + 1))
    local l0; l0="$(loadavg)"
    say "step $I/$NSTEPS: $name (timeout ${limit}s; load $l0)"
    local s0; s0=$(date +%s)
    timeout --kill-after=20 "$limit" "$@" > "$LOGS/$key.log" 2>&1 &
    local pid=$!
    while kill -0 "$pid" 2>/dev/null; do
        for _ in $(seq 60); do
            sleep 1
            kill -0 "$pid" 2>/dev/null || break
        done
        kill -0 "$pid" 2>/dev/null && say "    ... $name still running ($(( $(date +%s) - s0 ))s)"
    done
    wait "$pid"
    local rc=$?
    local secs=$(( $(date +%s) - s0 ))
    printf '%s\t%s\t%s\t%s\t%s\t%s\n' "$key" "$name" "$rc" "$secs" "$l0" "$(loadavg)" >> "$STEPS"
    if [[ $rc == 0 ]]; then
        say "    done in ${secs}s"
    else
        [[ $rc == 124 || $rc == 137 ]] && say "    TIMED OUT after ${secs}s (see $LOGS/$key.log)" || say "    FAILED (exit $rc) after ${secs}s; last lines of $LOGS/$key.log:"
        tail -n 5 "$LOGS/$key.log" | sed 's/^/        /'
        FAILED=1
    fi
    return 0
}

say "LCX benchmarks ($([[ $QUICK == 1 ]] && echo quick || echo full)), commit $SHA, $(nproc) cores, load $(loadavg); logs in ${LOGS#"$ROOT"/}"

# ONNX Runtime for the agent (inference bench and the ONNX lockstep run)
ORT_LIB="$(timeout 600 scripts/setup-python.sh 2> "$LOGS/setup-python.log" | tail -n1)"
if [[ -n "$ORT_LIB" && -f "$ORT_LIB" ]]; then
    export ORT_DYLIB_PATH="$ORT_LIB"
else
    say "warning: scripts/setup-python.sh gave no ONNX Runtime library; the ONNX steps will fail (see setup-python.log)"
fi

BENCHES=("-p lcx-proto --bench complex_insert" "-p lcx-server --bench load" "-p lcx-sim --bench env_throughput"
    "-p lcx-sim --bench lockstep_http" "-p lcx-agent --bench inference")
if [[ $BUILD == 1 ]]; then
    # one --no-run per bench, with exactly the flags used below: cargo unifies
    # features over the selected packages only, so a combined build would not
    # produce the same artifacts
    step build "build (cargo bench --no-run per bench; cargo build --release of the four binaries)" 2400 \
        bash -c "set -e; $(for b in "${BENCHES[@]}"; do printf 'cargo bench --no-run %s; ' "$b"; done) cargo build --release -p lcx -p lcx-server -p lcx-sim -p lcx-agent"
fi

if [[ $QUICK == 1 ]]; then
    CRIT=(--warm-up-time 1 --measurement-time 1)
    LOAD=(--quick)
    SECS=1
    OBS=300
    UP_MAX=120
    export LCX_BENCH_QUICK=1
else
    CRIT=()
    LOAD=()
    SECS=5
    OBS=1500
    UP_MAX=300 # an LCCA run takes about 40 s under load 6; a policy that stalls is cut off here
    unset LCX_BENCH_QUICK
fi

step complex "complex insertions/s (criterion, 1,000 and 100,000 observations)" 900 \
    cargo bench -p lcx-proto --bench complex_insert -- "${CRIT[@]}"
step load "server load (64 clients, durable commits)" 900 \
    cargo bench -p lcx-server --bench load -- "${LOAD[@]}"
step env "batched env agent-decisions/s (--secs $SECS)" 600 \
    cargo bench -p lcx-sim --bench env_throughput -- --secs "$SECS"
step lockstep "lockstep sim over HTTP and over the act stream (--secs $SECS each)" 300 \
    cargo bench -p lcx-sim --bench lockstep_http -- --secs "$SECS"
step inference "policy inference latency (ONNX, batch 1)" 600 \
    cargo bench -p lcx-agent --bench inference

# lcx up: one 4-agent lockstep run per policy; summary.json is kept.
up() {
    local key="$1" name="$2"
    shift 2
    local out="$TMP/$key"
    step "$key" "$name" $((UP_MAX + 120)) target/release/lcx up "$@" --observations "$OBS" --seed 1 --quiet --max-seconds "$UP_MAX" --out "$out"
    [[ -f "$out/summary.json" ]] && cp "$out/summary.json" "$LOGS/$key.summary.json"
}
up up-lcca "lcx up --policy lcca ($OBS observations)" --policy lcca
# greedy rarely observes once little is left in sight: capped as in `lcx bench`
up up-greedy "lcx up --policy greedy ($OBS observations or 120000 ticks)" --policy greedy --ticks 120000
up up-onnx "lcx up --policy models/test-policy.onnx --stochastic ($OBS observations)" --policy models/test-policy.onnx --stochastic

echo "load_after=$(loadavg)" >> "$LOGS/meta.env"
say "all steps done; load $(loadavg)"
echo

"$PY" "$ROOT/bench/report.py" "$LOGS" "$RESULTS/$STEM.md" "$RESULTS/$STEM.csv" || FAILED=1
echo
say "saved ${RESULTS#"$ROOT"/}/$STEM.md, $STEM.csv and $STEM.logs/"
exit $FAILED
