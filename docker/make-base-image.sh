#!/usr/bin/env bash
# Build a local Debian bookworm base image from Debian's packages (no image registry needed):
#   docker/make-base-image.sh [TAG]        (default TAG: localhost/muav-base:bookworm)
# Needs root, debootstrap, and docker or podman. Then:
#   docker/run-demo.sh --base localhost/muav-base:bookworm
set -euo pipefail
tag=${1:-localhost/muav-base:bookworm}
engine=${ENGINE:-$(command -v podman || command -v docker || true)}
[ -n "$engine" ] || { echo "make-base-image: neither podman nor docker found" >&2; exit 2; }
command -v debootstrap >/dev/null || { echo "make-base-image: apt-get install debootstrap" >&2; exit 2; }
root=$(mktemp -d)
trap 'rm -rf "$root"' EXIT
debootstrap --variant=minbase --include=python3,python3-venv,ca-certificates \
    bookworm "$root" "${DEBIAN_MIRROR:-http://deb.debian.org/debian}"
rm -rf "$root"/var/lib/apt/lists/* "$root"/var/cache/apt/archives/*.deb
tar -C "$root" -c . | "$engine" import - "$tag"
echo "base image: $tag"
