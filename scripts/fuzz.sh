#!/usr/bin/env bash
# Runs the cargo-fuzz (libFuzzer) targets in fuzz/ for a bounded time each
# (docs/reliability.md): batch_decode (the server's JSON decoder and validation) and
# complex_ops (insert_observation / apply_delta). Not part of scripts/test.sh.
#
#   scripts/fuzz.sh [SECONDS_PER_TARGET] [TARGET...]     (default: 60 s, both)
#
# Each run prints libFuzzer's progress lines (`#N` = inputs executed so far)
# and final stats; its whole log is fuzz/artifacts/TARGET/last-run.log and a
# crashing input is saved under fuzz/artifacts/TARGET/ (replay it with
# `cargo fuzz run --fuzz-dir fuzz -O TARGET FILE`). The corpus grows in
# fuzz/corpus/TARGET (not in git), seeded from fuzz/seeds/TARGET. Each run
# prints libFuzzer's random seed (`INFO: Seed: N`); LCX_FUZZ_SEED=N makes
# the runs use N (libFuzzer's -seed=N), as it does for the property fuzzers
# in `cargo test`. SECONDS_PER_TARGET must be 1 or more.
#
# cargo-fuzz passes nightly-only flags (-Zsanitizer=address); the project's
# stable toolchain accepts them with RUSTC_BOOTSTRAP=1, set here for these
# builds only. LCX_FUZZ_UNCHECKED=1 makes complex_ops apply the deltas that
# apply_delta does not check (findings F1-F3 of docs/results/fuzz-2026-12-17.md).
set -euo pipefail
cd "$(dirname "$0")/.."

secs=${1:-60}
[ $# -gt 0 ] && shift
[[ "$secs" =~ ^[0-9]+$ && "$secs" -gt 0 ]] || { echo "fuzz.sh: SECONDS_PER_TARGET must be 1 or more, got '$secs'" >&2; exit 2; }
if [[ -n "${LCX_FUZZ_SEED:-}" && ! "$LCX_FUZZ_SEED" =~ ^[0-9]+$ ]]; then
    echo "fuzz.sh: LCX_FUZZ_SEED must be a decimal number, got '$LCX_FUZZ_SEED'" >&2
    exit 2
fi
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(batch_decode complex_ops)

command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --locked
export RUSTC_BOOTSTRAP=1
cargo fuzz build --fuzz-dir fuzz -O

status=0
for t in "${targets[@]}"; do
    mkdir -p "fuzz/corpus/$t" "fuzz/artifacts/$t"
    if [ -d "fuzz/seeds/$t" ]; then
        cp -n "fuzz/seeds/$t"/* "fuzz/corpus/$t/" 2>/dev/null || true
    fi
    extra=()
    [ -f "fuzz/$t.dict" ] && extra+=("-dict=fuzz/$t.dict")
    # libFuzzer takes a 32-bit seed: the low 32 bits
    [ -n "${LCX_FUZZ_SEED:-}" ] && extra+=("-seed=$(( LCX_FUZZ_SEED & 0xFFFFFFFF ))")
    echo "== $t: ${secs} s"
    # -timeout: an input taking over 10 s is reported as a hang (a finding too)
    if ! cargo fuzz run --fuzz-dir fuzz -O "$t" "fuzz/corpus/$t" -- \
        -max_total_time="$secs" -timeout=10 -print_final_stats=1 "${extra[@]}" \
        >"fuzz/artifacts/$t/last-run.log" 2>&1; then
        status=1
        echo "== $t: CRASH (see fuzz/artifacts/$t/last-run.log)"
    fi
    grep -E '^INFO: Seed:|^#[0-9]+[[:space:]]+(INITED|DONE)|^stat::|^Done|SUMMARY|panicked|deadly signal|Test unit written' \
        "fuzz/artifacts/$t/last-run.log" | tail -n 12
done
exit $status
