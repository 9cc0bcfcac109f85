# syntax=docker/dockerfile:1
# vecomp service image (multi-stage).
#
#   builder: python3 + venv + gcc, pip installs the binary wheels and builds the project into /opt/venv
#   final:   the same base + /opt/venv, non-root user, no compilers, HEALTHCHECK
#
# BASE_IMAGE must provide (or be able to apt-get install) python3 >= 3.11 with venv:
#   localhost/debian-base:bookworm  (debootstrap'ed and `podman import`ed here; see docs/container.md)
#   python:3.11-slim                (where a registry is reachable)
# Both stages use the same BASE_IMAGE so the venv's interpreter path is valid in the final stage.
#
# Build on this machine kind (see .ci/container-smoke.sh and docs/container.md):
#   buildah bud --isolation chroot --format docker \
#     -v /etc/ssl/certs/ca-certificates.crt:/run/host-ca.crt:ro --build-arg PIP_CERT=/run/host-ca.crt \
#     -t localhost/vecomp:dev .

ARG BASE_IMAGE=localhost/debian-base:bookworm

# --------------------------------------------------------------------------- builder
FROM ${BASE_IMAGE} AS builder

ENV DEBIAN_FRONTEND=noninteractive \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONDONTWRITEBYTECODE=1

# python3 + venv from apt only if the base lacks them (the debootstrap base and python:*-slim have
# them); a C compiler and the Python headers for the compiled kernels (setup.py), in this stage
# only.
RUN set -eu; \
    pkgs=""; \
    python3 -c 'import sys, venv, ensurepip; assert sys.version_info >= (3, 11)' 2>/dev/null \
        || pkgs="python3 python3-venv"; \
    command -v gcc >/dev/null 2>&1 || pkgs="$pkgs gcc libc6-dev"; \
    python3 -c 'import sysconfig, os, sys; sys.exit(not os.path.exists(os.path.join(sysconfig.get_paths()["include"], "Python.h")))' \
        || pkgs="$pkgs python3-dev"; \
    if [ -n "$pkgs" ]; then \
        apt-get update; \
        apt-get install -y --no-install-recommends $pkgs; \
        rm -rf /var/lib/apt/lists/*; \
    fi; \
    python3 -m venv /opt/venv

# CA bundle of a TLS-intercepting proxy, mounted for the build only (empty = system trust store).
ARG PIP_CERT=
ARG PIP_INDEX_URL=
WORKDIR /src

# Dependencies first (their own layer: unchanged unless pyproject.toml changes); wheels only,
# so a missing wheel fails loudly instead of needing a compiler.
COPY pyproject.toml ./
RUN set -eu; \
    [ -n "$PIP_CERT" ] || unset PIP_CERT; \
    [ -n "$PIP_INDEX_URL" ] || unset PIP_INDEX_URL; \
    python3 -c 'import tomllib; print("\n".join(tomllib.load(open("pyproject.toml", "rb"))["project"]["dependencies"]))' > /tmp/requirements.txt; \
    /opt/venv/bin/pip install --only-binary=:all: -r /tmp/requirements.txt

# Then the project itself (Python and four C extensions; its build backend is fetched as wheels).
# pip is removed from the venv afterwards: the final image installs nothing.
COPY README.md setup.py ./
COPY solver ./solver
COPY service ./service
RUN set -eu; \
    [ -n "$PIP_CERT" ] || unset PIP_CERT; \
    [ -n "$PIP_INDEX_URL" ] || unset PIP_INDEX_URL; \
    /opt/venv/bin/pip install --no-deps . ; \
    /opt/venv/bin/pip check; \
    /opt/venv/bin/python -m pip uninstall -y -q pip; \
    /opt/venv/bin/vecomp --version; \
    cd /tmp && /opt/venv/bin/python -c 'import sys, service, solver.kernels as k; sys.exit(", ".join(k.missing()) or None)'

# --------------------------------------------------------------------------- final
FROM ${BASE_IMAGE} AS final

LABEL org.opencontainers.image.title="vecomp" \
      org.opencontainers.image.description="Optimized volumetric error compensation for five-axis machine tools (HTTP service)" \
      org.opencontainers.image.licenses="Apache-2.0"

ENV DEBIAN_FRONTEND=noninteractive
# Runtime python only if the base lacks it (no python3-venv, pip or compilers needed here).
RUN set -eu; \
    if ! python3 -c 'import sys; assert sys.version_info >= (3, 11)' 2>/dev/null; then \
        apt-get update; \
        apt-get install -y --no-install-recommends python3; \
        rm -rf /var/lib/apt/lists/*; \
    fi; \
    groupadd --system --gid 10001 vecomp; \
    useradd --system --uid 10001 --gid vecomp --no-create-home --home-dir /nonexistent \
        --shell /usr/sbin/nologin vecomp

COPY --from=builder /opt/venv /opt/venv

ENV PATH=/opt/venv/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    MPLBACKEND=Agg \
    MPLCONFIGDIR=/tmp/matplotlib \
    VECOMP_HOST=0.0.0.0 \
    VECOMP_PORT=8000 \
    VECOMP_WORKERS=2

WORKDIR /tmp
USER 10001:10001
EXPOSE 8000

# GET /health with the standard library (no curl in the image), on VECOMP_HOST:VECOMP_PORT
# (loopback when listening on all addresses).
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s --retries=3 \
    CMD ["python3", "-c", "import os, urllib.request as u; h = os.environ.get('VECOMP_HOST', ''); h = '127.0.0.1' if h in ('', '0.0.0.0', '::') else h; h = '[%s]' % h if ':' in h else h; u.urlopen('http://%s:%s/health' % (h, os.environ.get('VECOMP_PORT', '8000')), timeout=4).read()"]

# Shell form via `sh -c` so VECOMP_HOST/VECOMP_PORT/VECOMP_WORKERS (e.g. `-e VECOMP_WORKERS=4`)
# are read at start; `exec` makes vecomp/uvicorn PID 1 so it receives SIGTERM.
# Other VECOMP_* settings are read by the service itself.
CMD ["sh", "-c", "exec vecomp serve --host \"${VECOMP_HOST:-0.0.0.0}\" --port \"${VECOMP_PORT:-8000}\" --workers \"${VECOMP_WORKERS:-2}\""]
