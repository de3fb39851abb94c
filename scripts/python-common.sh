# Sourced by the Python set-up scripts (setup-python.sh, test-python.sh,
# smoke-rllib.sh); defines functions only.

# Prints a Python 3.11 interpreter ($PYTHON if set, else python3.11 or
# python3); the wheels used here (onnxruntime, lcx_env) are cp311.
pick_python() {
    local p candidates=(python3.11 python3)
    [[ -n "${PYTHON:-}" ]] && candidates=("$PYTHON")
    for p in "${candidates[@]}"; do
        if command -v "$p" >/dev/null 2>&1 && "$p" -c 'import sys; sys.exit(0 if sys.version_info[:2] == (3, 11) else 1)' 2>/dev/null; then
            echo "$p"; return 0
        fi
    done
    echo "error: Python 3.11 is needed (the onnxruntime and lcx_env wheels used here are cp311); set PYTHON=/path/to/python3.11" >&2
    return 1
}

# lcx_env_changed_since STAMP ROOT [EXT...]: prints one source of the lcx_env
# bindings (train/lcx_env, sim, proto, Cargo.lock) newer than STAMP, nothing
# when none is. Files count by extension: rs, toml and lock, plus any EXT given.
lcx_env_changed_since() {
    local stamp="$1" root="$2" ext
    shift 2
    local names=(-name '*.rs' -o -name '*.toml' -o -name '*.lock')
    for ext in "$@"; do names+=(-o -name "*.$ext"); done
    find "$root/train/lcx_env" "$root/sim/src" "$root/sim/Cargo.toml" "$root/proto/src" "$root/proto/Cargo.toml" "$root/Cargo.lock" \
        -newer "$stamp" -type f \( "${names[@]}" \) -not -path '*/target/*' 2>/dev/null | head -1
}
