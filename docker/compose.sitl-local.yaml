# Profile `sitl` with an ArduPlane SITL binary you already have, instead of building it from
# source: MUAV_SITL_DIR is a directory holding `arduplane` (x86-64 Linux, glibc) and its
# `plane.parm`, mounted read-only at /opt/ardupilot in both instances (Dockerfile.sitl's `local`
# target: a Debian base, a user, nothing fetched). Use it on top of compose.yaml:
#
#   MUAV_SITL_DIR=/path/to/sitl podman-compose -f docker/compose.yaml \
#       -f docker/compose.sitl-local.yaml --profile sitl up --build --exit-code-from gcs-sitl \
#       sitl1 sitl2 radar gcs-sitl
version: "3.9"

services:
  sitl1:
    build:
      target: local
    volumes:
      - ${MUAV_SITL_DIR:?set MUAV_SITL_DIR to a directory with arduplane and plane.parm}:/opt/ardupilot:ro

  sitl2:
    build:
      target: local
    volumes:
      - ${MUAV_SITL_DIR:?set MUAV_SITL_DIR to a directory with arduplane and plane.parm}:/opt/ardupilot:ro
