# muav in containers (docs/containers.md). From the repository root, with `out/` created first:
#
#   mkdir -p out && export MUAV_USER="$(id -u):$(id -g)"          # outputs belong to you
#   docker-compose -f docker/compose.yaml up --build --exit-code-from gcs   # emulated team
#   podman-compose -f docker/compose.yaml up --build --exit-code-from gcs   # the same, podman
#
#   # ArduPlane SITL team, with a local SITL binary (no build from source):
#   MUAV_SITL_DIR=/path/to/sitl podman-compose -f docker/compose.yaml \
#       -f docker/compose.sitl-local.yaml --profile sitl up --build --exit-code-from gcs-sitl \
#       sitl1 sitl2 radar gcs-sitl
#
# Variables: MUAV_BASE_IMAGE (the base image; a local one where no registry is reachable),
# MUAV_USER (uid:gid the muav services run as; default the image's user muav, uid 999),
# MUAV_OUT (the host directory for the outputs: tlog, summary.json, steps.csv, figures;
# default ./out), MUAV_DURATION and MUAV_SPEEDUP (the emulated run: 900 s planned at 10x; the
# fleet flies MUAV_FLEET_DURATION, 1000 s), MUAV_SITL_DURATION and MUAV_SITL_SPEEDUP (the SITL
# run: 300 planned steps at 10x), MUAV_SITL_BASE_IMAGE, ARDUPILOT_REF. The network is internal:
# nothing is published on the host and the containers reach nothing outside it (SITL's TCP
# ports bind all interfaces, so they stay inside it).
version: "3.9"  # the Compose Specification; the version key lets docker-compose 1.28+ read profiles

x-muav: &muav
  image: muav:latest
  build:
    context: ..
    dockerfile: docker/Dockerfile
    args:
      BASE_IMAGE: ${MUAV_BASE_IMAGE:-python:3.11-slim-bookworm}
  user: ${MUAV_USER:-muav}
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
  init: true  # SITL as PID 1 would ignore the SIGTERM of `down` / --exit-code-from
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
      - --duration
      - ${MUAV_DURATION:-900}
      - --out
      - /out/gcs
    volumes:
      - ${MUAV_OUT:-../out}:/out

  vehicles:
    <<: *muav
    depends_on: [gcs]
    # Its clock starts when it hears the ground station, whichever container starts first.
    # It flies longer than the station plans (MUAV_FLEET_DURATION > MUAV_DURATION): compose's
    # --exit-code-from stops everything when the first container ends, and that must be gcs.
    command:
      - vehicles
      - --scenario
      - paper
      - --gcs
      - udpout:gcs:14550
      - --clock
      - realtime
      - --speedup
      - ${MUAV_SPEEDUP:-10}
      - --duration
      - ${MUAV_FLEET_DURATION:-1000}

  # --- profile sitl: two ArduPlane SITL instances, the radar payload and a ground station ---
  # Homes = the paper scenario's [[vehicle]] positions and headings on the ground at the
  # base's altitude, as `muav sitl --scenario paper` sets them (the compose test checks).
  # Each instance: its own container (working directory /home/sitl), -I0 / -I1 (SERIAL0/1/2 on TCP 5760/5762/5763 and
  # 5770/5772/5773), sysid 1 / 2. SERIAL0 -> muav gcs, SERIAL1 -> muav radar. The muav TCP links
  # wait for SITL's ports (SERIAL1 opens only after SERIAL0 has a client), in any start order.
  sitl1:
    <<: *sitl
    command: [--model, plane, --speedup, "${MUAV_SITL_SPEEDUP:-10}",
              --defaults, /opt/ardupilot/plane.parm, -I0,
              --sysid, "1", --home, "40.2604057,-111.6487124,1400.00,0.0", -w]

  sitl2:
    <<: *sitl
    command: [--model, plane, --speedup, "${MUAV_SITL_SPEEDUP:-10}",
              --defaults, /opt/ardupilot/plane.parm, -I1,
              --sysid, "2", --home, "40.2288899,-111.6727944,1400.00,0.0", -w]

  radar:
    <<: *muav
    profiles: [sitl]
    depends_on: [sitl1, sitl2, gcs-sitl]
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
      - --duration
      - ${MUAV_SITL_DURATION:-300}
      - --out
      - /out/gcs-sitl
      - --idle-timeout
      - "60"
    volumes:
      - ${MUAV_OUT:-../out}:/out

networks:
  muav:
    internal: true
