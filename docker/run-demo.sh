#!/usr/bin/env bash
# Build the muav image and run the demo in containers: the emulated fleet and the ground station
# in two containers on their own network, then print the ground station's summary.
#
#   docker/run-demo.sh [--base IMAGE] [--engine docker|podman] [--out DIR] [--ca FILE]
#
# --ca: a CA bundle for pip inside the build, passed as a build secret (default: $PIP_CERT or
# $SSL_CERT_FILE when set), for networks whose TLS is intercepted by a proxy.
# --base: the base image (default python:3.11-slim-bookworm); where no registry is reachable use a
# local one, e.g. from docker/make-base-image.sh. With podman on a machine whose kernel or
# container sandbox is restricted, set PODMAN_OPTS (default here: --runtime runc, lowered ulimits).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
repo=$(dirname "$here")
base=python:3.11-slim-bookworm
engine=${ENGINE:-}
out=$repo/out/containers
ca=${PIP_CERT:-${SSL_CERT_FILE:-}}
while [ $# -gt 0 ]; do
  case $1 in
    --base) base=$2; shift 2 ;;
    --engine) engine=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --ca) ca=$2; shift 2 ;;
    *) echo "usage: $0 [--base IMAGE] [--engine docker|podman] [--out DIR] [--ca FILE]" >&2; exit 2 ;;
  esac
done
[ -n "$engine" ] || engine=$(command -v podman >/dev/null && echo podman || echo docker)
opts=()
if [ "$engine" = podman ]; then
  # shellcheck disable=SC2206
  opts=(${PODMAN_OPTS:---runtime runc --ulimit nofile=1024:1024 --ulimit nproc=4096:4096})
fi
net=muav-demo-$$
mkdir -p "$out"
chmod a+rwx "$out"
cleanup() {
  "$engine" rm -f "$net-gcs" "$net-vehicles" >/dev/null 2>&1 || true
  "$engine" network rm "$net" >/dev/null 2>&1 || true
}
trap cleanup EXIT

build_opts=()
[ -n "$ca" ] && [ -s "$ca" ] && build_opts=(--secret "id=cacert,src=$ca")
"$engine" build "${opts[@]}" "${build_opts[@]}" -f "$repo/docker/Dockerfile" --build-arg "BASE_IMAGE=$base" \
    -t muav:latest "$repo"
"$engine" network create "$net" >/dev/null
"$engine" run -d "${opts[@]}" --name "$net-gcs" --network "$net" --network-alias gcs \
    -v "$out:/out" muav:latest \
    gcs --listen udpin:0.0.0.0:14550 --scenario paper --planner ml --cost trace \
        --duration 300 --out /out/gcs --idle-timeout 20 >/dev/null
"$engine" run -d "${opts[@]}" --name "$net-vehicles" --network "$net" muav:latest \
    vehicles --scenario paper --gcs udpout:gcs:14550 --clock realtime --speedup 20 \
        --duration 300 >/dev/null
status=$("$engine" wait "$net-gcs")
"$engine" logs "$net-gcs" 2>&1 | tail -n 25
echo "ground station exited with $status; outputs in $out/gcs"
[ "$status" = 0 ]
