#!/usr/bin/env bash
# Builds the LCX container image (`lcx:local` unless LCX_IMAGE says) on this machine with no image
# registry: no `FROM debian` or `FROM rust` is pulled.
#
#   deploy/build-images.sh                 # release binaries (cargo build --release)
#   LCX_PROFILE=debug deploy/build-images.sh   # the debug binaries (what the test suite built)
#   LCX_BIN_DIR=DIR deploy/build-images.sh     # binaries from DIR, not built here
#   LCX_IMAGE=lcx:test deploy/build-images.sh  # another tag (its base: lcx-base:test)
#
# 1. builds lcx-server, lcx-sim and lcx-agent (cargo; a no-op when up to date);
# 2. assembles a root filesystem: the three binaries (debug info stripped),
#    the shared libraries `ldd` lists for them and for ONNX Runtime, the
#    dynamic loader, libonnxruntime.so.1.31.1 from the project's .venv (the
#    PyPI wheel, installed by scripts/setup-python.sh), the shipped models,
#    CA certificates, /etc/passwd and /etc/group with the user lcx (10001),
#    and /data, /logs and /tokens owned by it;
# 3. `docker import`s it as lcx-base:local (skipped when the tarball's
#    checksum equals the one the existing image carries), then builds
#    the image on it with deploy/Dockerfile (user, environment, labels).
#
# On a machine with a registry, `docker compose -f deploy/compose.yaml build`
# builds the same image from source with deploy/Dockerfile.online instead.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
PROFILE="${LCX_PROFILE:-release}"
IMAGE="${LCX_IMAGE:-lcx:local}"
BASE="${IMAGE%%:*}-base:${IMAGE#*:}"
BINS=(lcx-server lcx-sim lcx-agent)
started=$(date +%s)

if [[ -n "${LCX_BIN_DIR:-}" ]]; then
    BIN_DIR="$LCX_BIN_DIR"
else
    BIN_DIR="$ROOT/target/$PROFILE"
    flag=(); [[ "$PROFILE" == release ]] && flag=(--release)
    echo "build-images: cargo build ${flag[*]:-} (${BINS[*]})" >&2
    cargo build "${flag[@]}" --locked -p lcx-server -p lcx-sim -p lcx-agent --bins >&2
fi
for b in "${BINS[@]}"; do
    [[ -x "$BIN_DIR/$b" ]] || { echo "error: $BIN_DIR/$b is missing" >&2; exit 1; }
done
ORT_LIB="$(scripts/setup-python.sh | tail -n 1)"

ROOTFS="$(mktemp -d)"
trap 'rm -rf "$ROOTFS"' EXIT
mkdir -p "$ROOTFS"/{usr/local/bin,usr/lib,usr/lib64,opt/lcx/lib,opt/lcx/models,etc/ssl/certs,data,logs,tokens,tmp}
# Debian's usr-merged layout: /lib and /lib64 are links into /usr, so the
# paths ldd prints (and the loader path baked into each binary) resolve.
for d in lib lib64; do
    if [[ -L /$d ]]; then ln -s "usr/$d" "$ROOTFS/$d"; else mkdir -p "$ROOTFS/$d"; fi
done
for b in "${BINS[@]}"; do
    cp "$BIN_DIR/$b" "$ROOTFS/usr/local/bin/$b"
    strip --strip-debug "$ROOTFS/usr/local/bin/$b"
done
cp "$ORT_LIB" "$ROOTFS/opt/lcx/lib/"
cp models/*.onnx models/*.yaml "$ROOTFS/opt/lcx/models/" 2>/dev/null || true
[[ -f models/policy.onnx ]] || echo "build-images: warning: models/policy.onnx is missing; use LCX_POLICY=lcca" >&2

# Every shared library the binaries and ONNX Runtime load, at the same path
# as on this machine (the loader's own path is baked into each binary).
copy_libs() {
    ldd "$1" | awk '$2 == "=>" && $3 ~ /^\// {print $3} $1 ~ /^\// {print $1}' | while read -r lib; do
        [[ -e "$ROOTFS$lib" ]] && continue
        mkdir -p "$ROOTFS$(dirname "$lib")"
        cp -L "$lib" "$ROOTFS$lib"
    done
}
for b in "${BINS[@]}"; do copy_libs "$BIN_DIR/$b"; done
copy_libs "$ORT_LIB"
[[ -f /etc/ssl/certs/ca-certificates.crt ]] && cp /etc/ssl/certs/ca-certificates.crt "$ROOTFS/etc/ssl/certs/"
printf 'root:x:0:0:root:/root:/sbin/nologin\nlcx:x:10001:10001:lcx:/data:/sbin/nologin\n' > "$ROOTFS/etc/passwd"
printf 'root:x:0:\nlcx:x:10001:\n' > "$ROOTFS/etc/group"
chmod 1777 "$ROOTFS/tmp"
chown 10001:10001 "$ROOTFS/data" "$ROOTFS/logs" "$ROOTFS/tokens"

TAR="$(mktemp --suffix=.tar)"
trap 'rm -rf "$ROOTFS" "$TAR"' EXIT
# Reproducible tarball: fixed mtime and order, so its checksum only changes
# when a file does.
tar --sort=name --mtime=@0 --numeric-owner -C "$ROOTFS" -cf "$TAR" .
SUM="$(sha256sum "$TAR" | cut -c1-16)"
have="$(docker image inspect -f '{{ index .Config.Labels "lcx.rootfs" }}' "$BASE" 2>/dev/null || true)"
if [[ "$have" == "$SUM" ]]; then
    echo "build-images: $BASE is up to date ($SUM)" >&2
else
    echo "build-images: docker import $BASE ($(du -h "$TAR" | cut -f1), rootfs $SUM)" >&2
    docker import --change "LABEL lcx.rootfs=$SUM" "$TAR" "$BASE" >/dev/null
fi
docker build --quiet -f deploy/Dockerfile --build-arg "BASE=$BASE" -t "$IMAGE" --label "lcx.rootfs=$SUM" deploy >/dev/null
echo "build-images: $IMAGE ready in $(( $(date +%s) - started )) s ($(docker image inspect -f '{{ .Size }}' "$IMAGE" | awk '{printf "%.0f MB", $1/1e6}'))" >&2
