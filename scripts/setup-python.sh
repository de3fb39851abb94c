#!/usr/bin/env bash
# Creates the project's Python environment (.venv at the repository root) with
# ONNX Runtime 1.31.1, onnx and numpy, and prints the path of
# libonnxruntime.so.1.31.1 (what lcx-agent loads; export it as ORT_DYLIB_PATH
# or let the agent find it in .venv by itself).
#
# Idempotent: when the venv already has the pinned packages, it only prints
# the path. Python 3.11 is used (the wheel is cp311); set PYTHON to override.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
ORT_VERSION="1.31.1"
LIB_REL="lib/python3.11/site-packages/onnxruntime/capi/libonnxruntime.so.$ORT_VERSION"
LIB="$VENV/$LIB_REL"
# shellcheck source=python-common.sh
source "$ROOT/scripts/python-common.sh"

have_all() {
    [[ -x "$VENV/bin/python" && -f "$LIB" ]] || return 1
    "$VENV/bin/python" - "$ORT_VERSION" <<'PY' 2>/dev/null
import sys
import importlib.metadata as m
ok = m.version("onnxruntime") == sys.argv[1]
m.version("onnx"); m.version("numpy")
sys.exit(0 if ok else 1)
PY
}

if ! have_all; then
    PY="$(pick_python)"
    if [[ ! -x "$VENV/bin/python" ]]; then
        echo "creating $VENV with $PY" >&2
        "$PY" -m venv "$VENV"
    fi
    "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check \
        "onnxruntime==$ORT_VERSION" onnx numpy >&2
fi

if [[ ! -f "$LIB" ]]; then
    echo "error: $LIB is missing after installing onnxruntime==$ORT_VERSION" >&2
    exit 1
fi
echo "$LIB"
