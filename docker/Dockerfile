# One image for muav's four packages (muav_core, ground_station, sim_vehicles, muav).
#
#   docker build -f docker/Dockerfile -t muav .                 # from the repository root
#   docker build -f docker/Dockerfile --build-arg BASE_IMAGE=localhost/debian:bookworm -t muav .
#
# syntax note: RUN --mount needs BuildKit (docker >= 23 default) or podman/buildah.
# BASE_IMAGE is any Debian/Ubuntu-like image; python:3.11-slim-bookworm by default. Where no
# registry is reachable, point it at a local image (docker/make-base-image.sh builds one from
# Debian's packages with debootstrap). If the base has no python3 >= 3.11, it is installed with apt.
ARG BASE_IMAGE=python:3.11-slim-bookworm
FROM ${BASE_IMAGE}

ENV PYTHONDONTWRITEBYTECODE=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MPLBACKEND=Agg \
    MPLCONFIGDIR=/tmp/matplotlib \
    XDG_CACHE_HOME=/var/cache/muav \
    PATH=/opt/venv/bin:$PATH

RUN if ! python3 -c 'import sys, venv; assert sys.version_info >= (3, 11)' 2>/dev/null; then \
        apt-get update && \
        DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
            python3 python3-venv ca-certificates && \
        rm -rf /var/lib/apt/lists/*; \
    fi && \
    python3 -m venv /opt/venv

WORKDIR /opt/muav
COPY pyproject.toml README.md ./
COPY muav_core ./muav_core
COPY ground_station ./ground_station
COPY sim_vehicles ./sim_vehicles
COPY muav ./muav
COPY scenarios ./scenarios
# Generate the MAVLink dialect once at build time into a cache every user can read.
# Behind a TLS-intercepting proxy, pass its CA bundle as a build secret (never stored in the
# image): --secret id=cacert,src=/etc/ssl/certs/ca-certificates.crt
RUN --mount=type=secret,id=cacert \
    if [ -s /run/secrets/cacert ]; then export PIP_CERT=/run/secrets/cacert; fi && \
    pip install . && \
    python -m muav_core.mavlink.dialect path && \
    chmod -R a+rX /var/cache/muav && \
    useradd --system --create-home muav && mkdir -p /out && chown muav /out

# Runs as muav (uid 999) by default; any other uid works too (`--user UID:GID`, compose's
# MUAV_USER), so outputs on a bind mount belong to the host directory's owner.
USER muav
WORKDIR /home/muav
EXPOSE 14550/udp
ENTRYPOINT ["muav"]
CMD ["demo", "--out", "/out/demo"]
