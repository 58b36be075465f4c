#!/usr/bin/env bash
# Build the muav image and run the demo in containers: the emulated fleet and the ground station
# in two containers on their own internal network, then print the ground station's summary.
#
#   docker/run-demo.sh [--base IMAGE] [--engine docker|podman] [--out DIR] [--ca FILE]
#                      [--duration S] [--speedup X] [--build-only]
#
# --ca: a CA bundle for pip inside the build, passed as a build secret (default: $PIP_CERT or
# $SSL_CERT_FILE when set), for networks whose TLS is intercepted by a proxy.
# --base: the base image (default python:3.11-slim-bookworm); where no registry is reachable use a
# local one, e.g. from docker/make-base-image.sh.
# --build-only: build muav:latest and stop (e.g. before docker-compose 1.29, which cannot pass
# the CA secret).
# The containers run as the owner of --out (default out/containers), so the outputs are theirs.
# With podman on a machine whose kernel or container sandbox is restricted, set PODMAN_OPTS
# (default here: --runtime runc, lowered ulimits; see docker/podman-sandbox.conf).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
repo=$(dirname "$here")
base=python:3.11-slim-bookworm
engine=${ENGINE:-}
out=$repo/out/containers
ca=
env_ca=${PIP_CERT:-${SSL_CERT_FILE:-}}
duration=300
speedup=20
build_only=0
usage="usage: $0 [--base IMAGE] [--engine docker|podman] [--out DIR] [--ca FILE] [--duration S] [--speedup X] [--build-only]"
while [ $# -gt 0 ]; do
  case $1 in
    --base) base=$2; shift 2 ;;
    --engine) engine=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --ca) ca=$2; shift 2 ;;
    --duration) duration=$2; shift 2 ;;
    --speedup) speedup=$2; shift 2 ;;
    --build-only) build_only=1; shift ;;
    *) echo "$usage" >&2; exit 2 ;;
  esac
done
[ -n "$engine" ] || engine=$(command -v podman >/dev/null && echo podman || echo docker)
opts=()
if [ "$engine" = podman ]; then
  # shellcheck disable=SC2206
  opts=(${PODMAN_OPTS:---runtime runc --ulimit nofile=1024:1024 --ulimit nproc=4096:4096})
fi

if [ -n "$ca" ]; then
  [ -s "$ca" ] || { echo "run-demo: --ca $ca: no such file (or empty)" >&2; exit 2; }
elif [ -n "$env_ca" ] && [ -s "$env_ca" ]; then
  ca=$env_ca
fi
build_opts=()
[ -n "$ca" ] && build_opts=(--secret "id=cacert,src=$ca")
"$engine" build "${opts[@]}" "${build_opts[@]}" -f "$repo/docker/Dockerfile" --build-arg "BASE_IMAGE=$base" \
    -t muav:latest "$repo"
[ "$build_only" = 1 ] && exit 0

mkdir -p "$out"
# Run as the output directory's owner: the files written there are theirs, and the directory
# needs no world-writable mode. Rootless podman maps the caller to root in the container.
user=(--user "$(stat -c %u:%g "$out")")
if [ "$engine" = podman ] && [ "$(podman info --format '{{.Host.Security.Rootless}}')" = true ]; then
  user=(--userns keep-id)
fi
net=muav-demo-$$
cleanup() {
  "$engine" rm -f "$net-gcs" "$net-vehicles" >/dev/null 2>&1 || true
  "$engine" network rm "$net" >/dev/null 2>&1 || true
}
trap cleanup EXIT
"$engine" network create --internal "$net" >/dev/null
"$engine" run -d "${opts[@]}" "${user[@]}" --name "$net-gcs" --network "$net" --network-alias gcs \
    -v "$out:/out" muav:latest \
    gcs --listen udpin:0.0.0.0:14550 --scenario paper --planner ml --cost trace \
        --duration "$duration" --out /out/gcs --idle-timeout 20 >/dev/null
# The fleet starts its clock when it hears the ground station, so the start order is free.
"$engine" run -d "${opts[@]}" "${user[@]}" --name "$net-vehicles" --network "$net" muav:latest \
    vehicles --scenario paper --gcs udpout:gcs:14550 --clock realtime --speedup "$speedup" \
        --duration "$duration" >/dev/null
status=$("$engine" wait "$net-gcs")
"$engine" logs "$net-gcs" 2>&1 | tail -n 25
echo "ground station exited with $status; outputs in $out/gcs"
[ "$status" = 0 ]
