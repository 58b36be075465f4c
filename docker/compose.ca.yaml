# Pass a CA bundle to pip inside the muav image's build as a build secret (never stored in the
# image), for networks whose TLS is intercepted by a proxy. Build secrets need docker compose v2
# or podman-compose >= 1.1; docker-compose 1.29 has none (build the image with
# `docker/run-demo.sh --build-only --ca FILE` first, then `up` without --build):
#
#   MUAV_CA_FILE=/etc/ssl/certs/ca-certificates.crt podman-compose -f docker/compose.yaml \
#       -f docker/compose.ca.yaml up --build --exit-code-from gcs
version: "3.9"

x-ca: &ca
  build:
    context: ..
    dockerfile: docker/Dockerfile
    secrets: [cacert]

services:
  gcs: *ca
  vehicles: *ca
  radar: *ca
  gcs-sitl: *ca

secrets:
  cacert:
    file: ${MUAV_CA_FILE:?set MUAV_CA_FILE to the CA bundle pip must trust}
