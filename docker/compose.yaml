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

x-sitl: &sitl
  image: muav-sitl:latest
  build:
    context: .
    dockerfile: Dockerfile.sitl
    args:
      BASE_IMAGE: ${MUAV_SITL_BASE_IMAGE:-debian:bookworm-slim}
      ARDUPILOT_REF: ${ARDUPILOT_REF:-master}
  profiles: [sitl]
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

  # --- profile sitl: two ArduPlane SITL instances, the radar payload and a ground station ---
  # docker compose -f docker/compose.yaml --profile sitl up --build sitl1 sitl2 radar gcs-sitl
  # Home = the paper scenario's base (40.2469, -111.6493, 1400 m). Each instance: its own
  # container (working directory /home/sitl), -I0 / -I1 (SERIAL0/1/2 on TCP 5760/5762/5763 and
  # 5770/5772/5773), sysid 1 / 2. SERIAL0 -> muav gcs, SERIAL1 -> muav radar.
  sitl1:
    <<: *sitl
    command: [--model, plane, --speedup, "1", --defaults, /opt/ardupilot/plane.parm, -I0,
              --sysid, "1", --home, "40.2469,-111.6493,1400,0", -w]

  sitl2:
    <<: *sitl
    command: [--model, plane, --speedup, "1", --defaults, /opt/ardupilot/plane.parm, -I1,
              --sysid, "2", --home, "40.2469,-111.6493,1400,0", -w]

  radar:
    <<: *muav
    profiles: [sitl]
    depends_on: [sitl1, sitl2, gcs-sitl]
    restart: on-failure  # until the SITL instances accept TCP connections
    command:
      - radar
      - --vehicle
      - tcp:sitl1:5762
      - --vehicle
      - tcp:sitl2:5772
      - --scenario
      - paper
      - --out-link
      - udpout:gcs-sitl:14551

  gcs-sitl:
    <<: *muav
    profiles: [sitl]
    depends_on: [sitl1, sitl2]
    restart: on-failure
    command:
      - gcs
      - --vehicle
      - tcp:sitl1:5760
      - --vehicle
      - tcp:sitl2:5770
      - --vehicle
      - udpin:0.0.0.0:14551
      - --scenario
      - paper
      - --clock
      - realtime
      - --out
      - /out/gcs-sitl
      - --idle-timeout
      - "60"
    volumes:
      - ../out:/out

networks:
  muav: {}
