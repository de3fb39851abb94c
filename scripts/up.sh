#!/usr/bin/env bash
# The main job from a fresh clone: set up the Python venv with ONNX Runtime,
# build every binary in release mode, and run a 4-agent exploration on the
# embedded defaults (`lcx up`: lockstep, seed 1, 10 obstacles, stop at 1500
# observations, shipped policy). Extra arguments go to `lcx up`
# (`target/release/lcx up --help`).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
ORT_DYLIB_PATH="$(scripts/setup-python.sh | tail -n 1)"
export ORT_DYLIB_PATH
cargo build --release --locked --bins
exec target/release/lcx up "$@"
