#!/usr/bin/env bash
# Python side of the test suite: the lcx_env bindings (PyO3 + maturin), the
# MA-POCA trainer (train/lcx_train) and its tests (train/tests).
#
#   scripts/test-python.sh            # set up (idempotent) + build bindings + ruff + pytest
#   scripts/test-python.sh --setup    # only install packages and build the bindings
#   scripts/test-python.sh -- -k onnx # extra arguments after -- go to pytest
#
# Uses the repository's .venv (created by scripts/setup-python.sh). Installs
# the trainer package in editable mode with the packages train/pyproject.toml
# declares, its dependencies and the `dev` extra (`pip install -e
# "train[dev]"`; torch from PyPI pulls CUDA wheels, ~3 GB, once), so that
# `python -m lcx_train ...` works from any directory. pip runs only when a
# declared requirement is missing or at the wrong version, or lcx_train does
# not import from this checkout.
# The bindings are rebuilt only when their Rust sources (train/lcx_env,
# sim/, proto/) are newer than the installed module. Cargo shares
# target/ with the workspace (CARGO_TARGET_DIR) so the sim is not rebuilt.
# Before pytest, `ruff check train` (configuration in train/pyproject.toml);
# a lint failure fails the script, after pytest has run.
# pytest exit code 5 (no tests collected) is a failure here: this suite
# always has tests.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
PY="$VENV/bin/python"
# shellcheck source=python-common.sh
source "$ROOT/scripts/python-common.sh"
SETUP_ONLY=0
PYTEST_ARGS=()
while [[ $# -gt 0 ]]; do
    case "$1" in
        --setup) SETUP_ONLY=1; shift ;;
        --) shift; PYTEST_ARGS=("$@"); break ;;
        *) PYTEST_ARGS+=("$1"); shift ;;
    esac
done

bash "$ROOT/scripts/setup-python.sh" >/dev/null

# --- packages: the one list is train/pyproject.toml's ------------------------
# Exits 0 when every requirement train/pyproject.toml declares (dependencies
# and the dev extra) is installed at a version it allows.
have_reqs() {
    "$PY" -I - "$ROOT/train/pyproject.toml" <<'PY' 2>/dev/null
import importlib.metadata as m, sys, tomllib
from packaging.requirements import Requirement
project = tomllib.load(open(sys.argv[1], "rb"))["project"]
for line in project["dependencies"] + project["optional-dependencies"]["dev"]:
    req = Requirement(line)
    if not req.specifier.contains(m.version(req.name), prereleases=True):
        sys.exit(1)
PY
}

# --- the trainer package (editable: the venv imports train/lcx_train itself) ---
# -I: isolated mode, so the current directory (train/ perhaps) does not count
lcx_train_installed() {
    "$PY" -I - "$ROOT/train/lcx_train" <<'PY' 2>/dev/null
import os, sys
import lcx_train
here = os.path.realpath(os.path.dirname(lcx_train.__file__))
sys.exit(0 if here == os.path.realpath(sys.argv[1]) else 1)
PY
}
if ! have_reqs || ! lcx_train_installed; then
    echo "test-python: installing lcx_train (editable) and train/pyproject.toml's packages into $VENV (torch is large; first time only)" >&2
    "$PY" -m pip install --quiet --disable-pip-version-check -e "$ROOT/train[dev]" >&2
    if ! lcx_train_installed; then
        echo "error: lcx_train does not import from $ROOT/train after pip install -e" >&2
        exit 1
    fi
fi

# --- bindings -------------------------------------------------------------
STAMP="$VENV/.lcx_env.stamp"
need_build=1
if [[ -f "$STAMP" ]] && "$PY" -c 'import lcx_env' 2>/dev/null; then
    newer="$(lcx_env_changed_since "$STAMP" "$ROOT")"
    [[ -z "$newer" ]] && need_build=0
fi
if [[ $need_build == 1 ]]; then
    echo "test-python: building lcx_env bindings (maturin, release)" >&2
    (
        cd "$ROOT/train/lcx_env"
        export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$ROOT/target}"
        export VIRTUAL_ENV="$VENV"
        "$VENV/bin/maturin" develop --release --quiet >&2
    )
    touch "$STAMP"
fi

if [[ $SETUP_ONLY == 1 ]]; then
    exit 0
fi

# --- lint, then tests ----------------------------------------------------------
cd "$ROOT"
set +e
"$VENV/bin/ruff" check train
lint=$?
set -e
[[ $lint == 0 ]] || echo "test-python: ruff check train failed (see above); running pytest anyway" >&2

cd "$ROOT/train"
set +e
"$PY" -m pytest -q tests "${PYTEST_ARGS[@]}"
rc=$?
set -e
if [[ $rc == 5 ]]; then
    echo "test-python: pytest collected no tests (treated as a failure)" >&2
    exit 1
fi
if [[ $rc == 0 && $lint != 0 ]]; then
    echo "test-python: pytest passed, ruff check train failed" >&2
    exit 1
fi
exit $rc
