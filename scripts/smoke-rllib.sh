#!/usr/bin/env bash
# Smoke test of the "scale out" path of docs/training.md section 9: one RLlib
# PPO iteration (one parameter-shared policy) on lcx_env.LcxParallelEnv
# through RLlib's ParallelPettingZooEnv wrapper, on this machine (CPU only).
#
#   scripts/smoke-rllib.sh            # set up (idempotent) + run train/rllib_smoke.py
#   scripts/smoke-rllib.sh --setup    # only create the venv, install, build the wheel
#   scripts/smoke-rllib.sh -- --iterations 2   # arguments after -- go to rllib_smoke.py
#
# Uses its own venv, .venv-rllib at the repository root, never the project's
# .venv: ray[rllib] pins gymnasium exactly (2.61: gymnasium==1.2.2), the
# project's trainer uses gymnasium 1.4 / pettingzoo 1.27. Installs
# ray[rllib], torch (CPU index when reachable, else PyPI, which pulls the CUDA
# wheels, ~3 GB, once), a pettingzoo that accepts ray's gymnasium, maturin,
# and lcx_env built as a wheel (what cluster nodes install) from
# $CARGO_TARGET_DIR/wheels. A second run skips whatever is already installed;
# the wheel is rebuilt only when the Rust sources are newer than the
# installed one. Results: train/results/rllib-smoke/{result.json,log.txt}.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv-rllib"
PY="$VENV/bin/python"
# shellcheck source=python-common.sh
source "$ROOT/scripts/python-common.sh"
OUT="$ROOT/train/results/rllib-smoke"
RAY_VERSION="${RAY_VERSION:-2.61.0}"
SETUP_ONLY=0
SMOKE_ARGS=()
while [[ $# -gt 0 ]]; do
    case "$1" in
        --setup) SETUP_ONLY=1; shift ;;
        --) shift; SMOKE_ARGS=("$@"); break ;;
        *) SMOKE_ARGS+=("$1"); shift ;;
    esac
done

say() { echo "smoke-rllib: $*" >&2; }
PIP=(nice -n 10 "$PY" -m pip --disable-pip-version-check)
t_setup0=$(date +%s)

# --- venv -----------------------------------------------------------------
if [[ ! -x "$PY" ]]; then
    BASE="$(pick_python)"
    say "creating $VENV with $BASE"
    "$BASE" -m venv "$VENV"
    "${PIP[@]}" install --quiet --upgrade pip
fi

have() {  # have DIST [VERSION-PREFIX]
    "$PY" - "$@" <<'PY' 2>/dev/null
import importlib.metadata as m, sys
v = m.version(sys.argv[1])
sys.exit(0 if len(sys.argv) < 3 or v.startswith(sys.argv[2]) else 1)
PY
}

# --- torch (before ray, so ray's deps do not drag in another build) -------
if ! have torch; then
    if timeout 15 "$PY" -c 'import urllib.request; urllib.request.urlopen("https://download.pytorch.org/whl/cpu/", timeout=10)' 2>/dev/null; then
        say "installing torch (CPU build from download.pytorch.org)"
        "${PIP[@]}" install --quiet torch --index-url https://download.pytorch.org/whl/cpu
    else
        say "download.pytorch.org unreachable: installing torch from PyPI (CUDA wheels, ~3 GB, first time only)"
        "${PIP[@]}" install --quiet torch
    fi
else
    say "torch $("$PY" -c 'import importlib.metadata as m; print(m.version("torch"))') already installed"
fi

# --- ray[rllib], pettingzoo, maturin --------------------------------------
if ! have ray "$RAY_VERSION" || ! have pettingzoo || ! have maturin || ! have dm-tree; then
    say "installing ray[rllib]==$RAY_VERSION, pettingzoo, maturin"
    "${PIP[@]}" install --quiet "ray[rllib]==$RAY_VERSION" "pettingzoo>=1.25" "maturin>=1.8,<2"
else
    say "ray $RAY_VERSION, pettingzoo, maturin already installed"
fi

# --- lcx_env as a wheel ---------------------------------------------------
STAMP="$VENV/.lcx_env-wheel.stamp"
need_build=1
if [[ -f "$STAMP" ]] && (cd /tmp && "$PY" -c 'import lcx_env') 2>/dev/null; then
    newer="$(lcx_env_changed_since "$STAMP" "$ROOT" py)"
    [[ -z "$newer" ]] && need_build=0
fi
if [[ $need_build == 1 ]]; then
    export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$ROOT/target}"
    say "building the lcx_env wheel (maturin build --release; CARGO_TARGET_DIR=$CARGO_TARGET_DIR)"
    t0=$(date +%s)
    (
        cd "$ROOT/train/lcx_env"
        nice -n 10 "$VENV/bin/maturin" build --release --quiet --interpreter "$PY" >&2
    )
    whl="$(ls -t "$CARGO_TARGET_DIR"/wheels/lcx_env-*-cp311-*.whl | head -1)"
    say "installing $whl (built in $(( $(date +%s) - t0 )) s)"
    "${PIP[@]}" install --quiet --force-reinstall --no-deps "$whl"
    touch "$STAMP"
else
    say "lcx_env wheel already installed and up to date"
fi
setup_s=$(( $(date +%s) - t_setup0 ))
say "setup took ${setup_s} s"
# the first (full) install time is kept for the report; later runs only add to it
[[ -f "$VENV/.install_seconds" ]] || echo "$setup_s" > "$VENV/.install_seconds"

if [[ $SETUP_ONLY == 1 ]]; then
    exit 0
fi

# --- the smoke run --------------------------------------------------------
mkdir -p "$OUT"
FULL_LOG="$VENV/last-smoke.log"
say "running train/rllib_smoke.py (full log: $FULL_LOG)"
set +e
# run outside train/ so `lcx_env` is the installed wheel, not the source tree
( cd /tmp && LCX_RLLIB_INSTALL_S="$(cat "$VENV/.install_seconds")" LCX_RLLIB_SETUP_S="$setup_s" \
    timeout "${SMOKE_TIMEOUT:-1500}" "$PY" "$ROOT/train/rllib_smoke.py" --out "$OUT" "${SMOKE_ARGS[@]}" ) 2>&1 | tee "$FULL_LOG"
rc=${PIPESTATUS[0]}
set -e
# log.txt: without Ray's colour codes; the head and the tail when it is long
strip() { sed 's/\x1b\[[0-9;]*m//g' "$FULL_LOG"; }
n=$(wc -l < "$FULL_LOG")
if (( n > 190 )); then
    { strip | head -n 60; echo "[... $(( n - 180 )) lines left out by scripts/smoke-rllib.sh ...]"; strip | tail -n 120; } > "$OUT/log.txt"
else
    strip > "$OUT/log.txt"
fi
say "exit code $rc; results in $OUT"
exit $rc
