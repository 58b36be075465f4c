# muav in containers. From the repository root:
#
#   docker compose -f docker/compose.yaml up --build              # emulated team + ground station
#   docker compose -f docker/compose.yaml --profile sitl up       # ArduPlane SITL team (see README)
#
# MUAV_BASE_IMAGE overrides the base image (a local one where no registry is reachable).
# Outputs (tlog, summary.json, steps.csv, figures) land in ./out on the host.
version: "3.9"  # the Compose Specification; the version key lets docker-compose 1.28+ read profiles

x-muav: &muav
  image: muav:latest
  build:
    context: ..
    dockerfile: docker/Dockerfile
    args:
      BASE_IMAGE: ${MUAV_BASE_IMAGE:-python:3.11-slim-bookworm}
  networks: [muav]

services:
  gcs:
    <<: *muav
    command:
      - gcs
      - --listen
      - udpin:0.0.0.0:14550
      - --scenario
      - paper
      - --planner
      - ml
      - --cost
      - trace
      - --out
      - /out/gcs
    volumes:
      - ../out:/out

  vehicles:
    <<: *muav
    depends_on: [gcs]
    command:
      - vehicles
      - --scenario
      - paper
      - --gcs
      - udpout:gcs:14550
      - --clock
      - realtime
      - --speedup
      - "10"

networks:
  muav: {}
