# The LCX image, built offline on the base deploy/build-images.sh imports
# (binaries, their shared libraries, ONNX Runtime, models): no registry.
# On a machine with one, deploy/Dockerfile.online builds the same from source.
ARG BASE=lcx-base:local
FROM ${BASE}
ENV ORT_DYLIB_PATH=/opt/lcx/lib/libonnxruntime.so.1.31.1 \
    PATH=/usr/local/bin
USER 10001:10001
WORKDIR /data
