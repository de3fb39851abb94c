#!/usr/bin/env bash
# The whole test suite, from a fresh clone: sets up what it needs (the
# project's Python venv with ONNX Runtime from PyPI), checks formatting and
# lints (rustfmt, clippy with warnings as errors), then runs every Rust test
# of the workspace (unit, property, HTTP, cross-process), then the Python
# suite (bindings, MA-POCA trainer, ONNX export; ruff first) with torch from
# PyPI; then, where a Docker engine answers, the docker compose deployment
# end to end (deploy/test-compose.sh). Debian's chromium is installed first
# (as root, with apt-get) for the live viewer's browser test.
#
# Under CI=true (CI sets it) every part is required: a missing Chromium,
# Docker engine, gudhi or agent binary fails the run with a message saying
# which. Elsewhere a part that cannot run is skipped, and every skip (of
# this script, of a Rust test through lcx_tests::skip, of pytest) is listed
# in the final summary, one line each.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"

CI_RUN=0
case "${CI:-}" in true | TRUE | True | 1 | yes) CI_RUN=1 ;; esac
# every part appends the tests it skipped here; printed at the end, whatever the outcome
LCX_SKIP_LOG="$(mktemp)"
export LCX_SKIP_LOG
STARTED=$(date +%s)
summary() {
    local rc=$?
    echo "== summary: $(( $(date +%s) - STARTED )) s, exit $rc"
    if [[ -s "$LCX_SKIP_LOG" ]]; then
        echo "skipped (each would fail under CI=true):"
        sed 's/^/  /' "$LCX_SKIP_LOG"
    elif [[ $rc == 0 ]]; then
        echo "nothing skipped"
    fi
    rm -f "$LCX_SKIP_LOG"
}
trap summary EXIT
# skipped WHAT: a part that cannot run here; fatal under CI=true
skipped() {
    if [[ $CI_RUN == 1 ]]; then
        echo "FAILED: required under CI=true: $1" >&2
        exit 1
    fi
    echo "SKIPPED: $1"
    echo "test.sh: SKIPPED $1" >> "$LCX_SKIP_LOG"
}

echo "== set-up: Python venv with onnxruntime"
ORT_DYLIB_PATH="$(scripts/setup-python.sh | tail -n 1)"
export ORT_DYLIB_PATH
echo "ORT_DYLIB_PATH=$ORT_DYLIB_PATH"

echo "== set-up: Chromium for the viewer's browser test (tests/tests/viewer_browser.rs)"
if command -v chromium >/dev/null 2>&1; then
    echo "chromium: $(command -v chromium)"
elif [[ $(id -u) == 0 ]] && command -v apt-get >/dev/null 2>&1; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get install -y -qq --no-install-recommends chromium >/dev/null 2>&1 \
        || { apt-get update -qq >/dev/null 2>&1 && apt-get install -y -qq --no-install-recommends chromium >/dev/null 2>&1; } \
        || echo "WARNING: could not install Debian's chromium"
    if command -v chromium >/dev/null 2>&1; then
        echo "chromium installed: $(command -v chromium)"
    elif [[ $CI_RUN == 1 ]]; then
        echo "FAILED: required under CI=true: Chromium for tests/tests/viewer_browser.rs (apt-get install chromium failed)" >&2
        exit 1
    fi
elif [[ $CI_RUN == 1 ]]; then
    echo "FAILED: required under CI=true: Chromium for tests/tests/viewer_browser.rs (none installed, no root apt-get)" >&2
    exit 1
else
    echo "WARNING: no chromium and no root apt-get to install it: the viewer's browser test will be skipped"
fi

echo "== cargo fmt --check (the workspace and the bindings)"
cargo fmt --all --check
(cd train/lcx_env && cargo fmt --check)

echo "== module imports: no circle inside any crate"
python3 scripts/module_graph.py >/dev/null || { python3 scripts/module_graph.py | grep -B20 "IMPORT CIRCLE"; exit 1; }

echo "== docs: every repository path they cite exists"
python3 scripts/check_doc_paths.py

echo "== cargo clippy (warnings are errors)"
cargo clippy --workspace --all-targets --locked -- -D warnings

echo "== cargo clippy: no function over 80 lines in library and binary code (clippy.toml)"
cargo clippy --workspace --lib --bins --locked -- -D warnings -D clippy::too_many_lines

echo "== cargo doc (rustdoc warnings are errors)"
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --locked

echo "== cargo build (tests need the binaries)"
cargo build --workspace --bins --locked

echo "== cargo test --workspace"
cargo test --workspace --locked --no-fail-fast

echo "== Python: bindings (PyO3), trainer, export (pytest)"
scripts/test-python.sh

echo "== docker compose: the 4-agent run in containers (deploy/test-compose.sh)"
if docker info >/dev/null 2>&1; then
    # the debug binaries the steps above built, not a release build of its own
    LCX_PROFILE=debug LCX_BIN_DIR="$ROOT/target/debug" deploy/test-compose.sh
else
    skipped "deploy/test-compose.sh: no Docker engine answers \`docker info\` here"
fi
