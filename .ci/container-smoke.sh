#!/usr/bin/env bash
# Container smoke test (issue 4, item 7), run by .ci/run as root on a Debian bookworm-like host.
#
#   1. installs buildah, podman, runc and debootstrap with apt-get if missing;
#   2. makes the base image $BASE_IMAGE (debootstrap minbase bookworm + python3 + python3-venv,
#      `podman import`) unless it already exists -- no registry is needed;
#   3. builds the Dockerfile with `buildah bud --isolation chroot`, mounting the host CA bundle
#      for pip (TLS proxy) during the build only;
#   4. runs the image with podman (runc runtime, a generated containers.conf with
#      `default_ulimits = []`, --network host, a free port), waits for /health, POSTs a small
#      program with the bundled demo machine to /v1/compensate and checks the provenance comment;
#   5. checks the final image: non-root user, no C compiler, HEALTHCHECK works, clean SIGTERM stop;
#      prints build time and image size.
# The container is always removed (trap). Images are kept (the base is reused by later runs).
#
# Environment (all optional):
#   BASE_IMAGE       base image name             (default localhost/debian-base:bookworm)
#   VECOMP_IMAGE     tag of the built image      (default localhost/vecomp:smoke)
#   DEBIAN_SUITE     suite for debootstrap       (default bookworm)
#   DEBIAN_MIRROR    mirror for debootstrap      (default: from /etc/apt/sources.list.d/debian.sources)
#   CA_BUNDLE        CA bundle mounted for pip   (default /etc/ssl/certs/ca-certificates.crt; "" = none)
#   HEALTH_TIMEOUT   seconds to wait for /health (default 60)
#   SMOKE_PORT       host port                   (default: a free port)
#   SMOKE_REBUILD_BASE=1  re-create the base image even if it exists
#   SMOKE_RMI=1      remove the built image at the end
#   SMOKE_BUILD_ONLY=1  make the base and build the image, then stop (e.g. `make image`)
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD

BASE_IMAGE=${BASE_IMAGE:-localhost/debian-base:bookworm}
IMAGE=${VECOMP_IMAGE:-localhost/vecomp:smoke}
SUITE=${DEBIAN_SUITE:-bookworm}
CA_BUNDLE=${CA_BUNDLE-/etc/ssl/certs/ca-certificates.crt}
HEALTH_TIMEOUT=${HEALTH_TIMEOUT:-60}
MACHINE_JSON=$ROOT/solver/data/demo-wCBXbZYt.json
PY=${PYTHON:-python3}
export DEBIAN_FRONTEND=noninteractive

log() { printf '[container-smoke %s] %s\n' "$(date +%H:%M:%S)" "$*" >&2; }
die() { log "FAIL: $*"; exit 1; }

[ "$(id -u)" = 0 ] || die "must run as root (apt-get, debootstrap, rootful buildah/podman)"
command -v "$PY" >/dev/null || die "$PY not found (the host-side HTTP checks use it)"
[ -r "$MACHINE_JSON" ] || die "demo machine $MACHINE_JSON not found"

WORK=$(mktemp -d /tmp/vecomp-smoke.XXXXXX)
CNAME=vecomp-smoke-$$
CID=
STATUS=fail

cleanup() {
  local rc=$?
  set +e
  if [ -n "$CID" ]; then
    if [ "$STATUS" != ok ]; then
      log "container logs (last 80 lines):"
      podman logs --tail 80 "$CID" >&2 2>&1
    fi
    pm rm -f -t 2 "$CID" >/dev/null 2>&1
  fi
  if [ "${SMOKE_RMI:-0}" = 1 ]; then podman rmi -f "$IMAGE" >/dev/null 2>&1; fi
  # a failed debootstrap may leave mounts inside the rootfs: unmount before deleting
  if [ -d "$WORK/rootfs" ]; then
    awk -v r="$WORK/rootfs" 'index($2, r) == 1 {print $2}' /proc/mounts | sort -r |
      while read -r m; do umount -l "$m"; done
  fi
  rm -rf "$WORK"
  if [ "$rc" = 0 ] && [ "$STATUS" = ok ]; then log "PASS"; else log "FAILED (exit $rc)"; fi
  exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

T0=$SECONDS

# --------------------------------------------------------------------------- 1. tools
missing=()
command -v buildah >/dev/null || missing+=(buildah)
command -v podman >/dev/null || missing+=(podman)
command -v runc >/dev/null || [ -x /usr/sbin/runc ] || missing+=(runc)
command -v debootstrap >/dev/null || [ -x /usr/sbin/debootstrap ] || missing+=(debootstrap)
if [ "${#missing[@]}" -gt 0 ]; then
  log "installing ${missing[*]}"
  apt-get update -q >/dev/null
  apt-get install -y -q --no-install-recommends "${missing[@]}" >/dev/null
fi
export PATH=$PATH:/usr/sbin:/sbin

# podman/buildah settings for this machine kind: runc (crun fails on cgroups/rlimits) and no
# default ulimits. CONTAINERS_CONF replaces the system containers.conf for this script only.
cat >"$WORK/containers.conf" <<'EOF'
[containers]
default_ulimits = []

[engine]
runtime = "runc"
EOF
export CONTAINERS_CONF=$WORK/containers.conf
# podman 4.3 logs "unable to get systemd connection" for the HEALTHCHECK timer on hosts without
# systemd; harmless (the check is run explicitly below), so those lines are filtered out.
# (stderr goes to a file, not a pipe: conmon inherits it and would keep a pipe open.)
pm() {
  local rc=0 err
  err=$(mktemp "$WORK/podman-err.XXXXXX")
  podman --runtime runc "$@" 2>"$err" || rc=$?
  grep -v 'unable to get systemd connection' "$err" >&2 || true
  return "$rc"
}

# --------------------------------------------------------------------------- 2. base image
debian_mirror() {
  if [ -n "${DEBIAN_MIRROR:-}" ]; then echo "$DEBIAN_MIRROR"; return; fi
  local f=/etc/apt/sources.list.d/debian.sources m=
  if [ -r "$f" ]; then # deb822: the URIs of the first stanza whose Suites has exactly $SUITE
    m=$(awk -v s="$SUITE" 'BEGIN { RS = "" }
      { u = ""; ok = 0; n = split($0, L, "\n")
        for (i = 1; i <= n; i++) {
          if (L[i] ~ /^URIs:/) { split(L[i], a, /[ \t]+/); u = a[2] }
          if (L[i] ~ /^Suites:/) { k = split(L[i], b, /[ \t]+/); for (j = 2; j <= k; j++) if (b[j] == s) ok = 1 }
        }
        if (ok && u != "") { print u; exit } }' "$f")
  fi
  if [ -z "$m" ] && [ -r /etc/apt/sources.list ]; then
    m=$(awk -v s="$SUITE" '$1 == "deb" { for (i = 2; i <= NF; i++) if ($i ~ /^[a-z]+:\/\//) { if ($(i+1) == s) { print $i; exit } break } }' /etc/apt/sources.list)
  fi
  echo "${m:-http://deb.debian.org/debian}"
}

if [ "${SMOKE_REBUILD_BASE:-0}" != 1 ] && podman image exists "$BASE_IMAGE"; then
  log "base image $BASE_IMAGE exists"
else
  MIRROR=$(debian_mirror)
  log "debootstrap $SUITE from $MIRROR (minbase + python3 python3-venv)"
  t=$SECONDS
  debootstrap --variant=minbase --include=python3,python3-venv "$SUITE" "$WORK/rootfs" "$MIRROR" \
    >"$WORK/debootstrap.log" 2>&1 || { tail -30 "$WORK/debootstrap.log" >&2; die "debootstrap failed"; }
  R=$WORK/rootfs
  # the host's apt sources (incl. updates/security) for any apt-get in the build
  if [ -r /etc/apt/sources.list.d/debian.sources ]; then
    cp /etc/apt/sources.list.d/debian.sources "$R/etc/apt/sources.list.d/debian.sources"
    rm -f "$R/etc/apt/sources.list"
  fi
  # trim: package caches and lists, docs (keeping copyright files), man pages, locales
  rm -rf "$R"/var/cache/apt/archives/*.deb "$R"/var/cache/apt/*.bin "$R"/var/lib/apt/lists/* \
    "$R"/usr/share/man/* "$R"/usr/share/info/* "$R"/usr/share/locale/* "$R"/var/log/*.log \
    "$R"/var/log/apt/* "$R"/tmp/* "$R"/root/.cache
  find "$R/usr/share/doc" -type f ! -name copyright -delete
  find "$R/usr/share/doc" -type l -delete
  tar --numeric-owner -C "$R" -c . |
    podman import --change 'CMD ["/bin/bash"]' - "$BASE_IMAGE" >/dev/null
  rm -rf "$R"
  log "base image $BASE_IMAGE imported in $((SECONDS - t)) s"
fi

# --------------------------------------------------------------------------- 3. build
BUILD_ARGS=(--build-arg "BASE_IMAGE=$BASE_IMAGE")
VOLUMES=()
if [ -n "$CA_BUNDLE" ] && [ -r "$CA_BUNDLE" ]; then
  VOLUMES=(-v "$CA_BUNDLE:/run/host-ca.crt:ro")
  BUILD_ARGS+=(--build-arg PIP_CERT=/run/host-ca.crt)
fi
log "buildah bud -> $IMAGE"
t=$SECONDS
# --format docker keeps HEALTHCHECK (the OCI image format has no such field)
buildah bud --isolation chroot --format docker --layers \
  "${BUILD_ARGS[@]}" "${VOLUMES[@]}" -f Dockerfile -t "$IMAGE" . >"$WORK/build.log" 2>&1 ||
  { tail -60 "$WORK/build.log" >&2; die "image build failed"; }
BUILD_S=$((SECONDS - t))
log "image built in $BUILD_S s"
if [ "${SMOKE_BUILD_ONLY:-0}" = 1 ]; then
  log "image $IMAGE: $(($(podman image inspect --format '{{.Size}}' "$IMAGE") / 1000000)) MB (SMOKE_BUILD_ONLY=1: not run)"
  STATUS=ok
  exit 0
fi

# --------------------------------------------------------------------------- 4. run
if [ -n "${SMOKE_PORT:-}" ]; then
  PORT=$SMOKE_PORT
else
  PORT=$("$PY" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
fi
log "podman run $IMAGE on 127.0.0.1:$PORT"
CID=$(pm run -d --name "$CNAME" --network host \
  -e VECOMP_HOST=127.0.0.1 -e VECOMP_PORT="$PORT" -e VECOMP_WORKERS=2 "$IMAGE")

t=$SECONDS
until "$PY" -c 'import sys, urllib.request; urllib.request.urlopen(sys.argv[1], timeout=2).read()' \
  "http://127.0.0.1:$PORT/health" 2>/dev/null; do
  [ "$(podman inspect --format '{{.State.Running}}' "$CID")" = true ] || die "container exited before /health answered"
  [ $((SECONDS - t)) -lt "$HEALTH_TIMEOUT" ] || die "/health did not answer within $HEALTH_TIMEOUT s"
  sleep 1
done
READY_S=$((SECONDS - t))
log "/health answered after $READY_S s"

"$PY" - "$PORT" "$MACHINE_JSON" <<'PY'
import json, sys, time, urllib.error, urllib.request

port, machine_path = sys.argv[1], sys.argv[2]
base = f"http://127.0.0.1:{port}"
with open(machine_path, encoding="utf-8") as f:
    machine = json.load(f)

with urllib.request.urlopen(base + "/health", timeout=10) as r:
    assert r.status == 200, r.status
    print(f"GET /health -> {r.status} {r.read()[:200].decode(errors='replace')}")

program = "\n".join([
    "(container smoke test)",
    "G21 G90 G94",
    "G0 X0 Y0 Z50 B0 C0",
    "G1 X100 Y50 Z-20 B15 C30 F1000",
    "G1 X-120 Y-40 Z-60 B30 C-45",
    "G1 X50 Y120 Z-10 B60 C90",
    "G0 Z50",
    "M30",
]) + "\n"
n_lines = len(program.splitlines())
body = json.dumps({"program": program, "machine": machine, "strategy": "optimized",
                   "operations": [{"lines": [1, n_lines], "process": "face_milling"}],
                   "options": {"include_points": True}}).encode()
req = urllib.request.Request(base + "/v1/compensate", data=body, method="POST",
                             headers={"Content-Type": "application/json", "Accept": "application/json"})
t = time.monotonic()
try:
    with urllib.request.urlopen(req, timeout=60) as r:
        status, text = r.status, r.read().decode()
except urllib.error.HTTPError as e:
    status, text = e.code, e.read().decode(errors="replace")
dt = time.monotonic() - t
print(f"POST /v1/compensate -> {status} in {dt * 1000:.0f} ms")
if status != 200:
    sys.exit(f"expected 200 from /v1/compensate, got {status}: {text[:2000]}")
data = json.loads(text)
out = data.get("program")
if not isinstance(out, str) or not out:
    sys.exit(f"response has no 'program' string: {text[:2000]}")
first = out.splitlines()[0]
print(f"first line: {first[:160]}")
if not first.startswith("(VECOMP-COMPENSATED"):
    sys.exit("first line of the compensated program is not a '(VECOMP-COMPENSATED ...' comment")
summary = data.get("summary")
if not isinstance(summary, dict) or "points" not in summary:
    sys.exit(f"response has no summary with 'points': {text[:2000]}")
print("summary:", json.dumps(summary)[:400])
PY

# --------------------------------------------------------------------------- 5. image checks
USER_CFG=$(podman image inspect --format '{{.Config.User}}' "$IMAGE")
UID_IN=$(podman exec "$CID" id -u)
log "image user '$USER_CFG', process uid $UID_IN"
[ -n "$USER_CFG" ] && [ "${USER_CFG%%:*}" != 0 ] && [ "${USER_CFG%%:*}" != root ] || die "image has no non-root USER"
[ "$UID_IN" != 0 ] || die "container runs as root"

podman exec "$CID" sh -c '
  found=0
  for c in gcc cc c++ g++ clang tcc; do
    if p=$(command -v "$c"); then echo "compiler present: $p"; found=1; fi
  done
  for d in /usr/bin /usr/local/bin /bin; do
    for f in "$d"/*-gcc "$d"/*-gcc-[0-9]* "$d"/gcc-[0-9]*; do
      if [ -e "$f" ]; then echo "compiler present: $f"; found=1; fi
    done
  done
  exit $found' >&2 || die "the final image contains a C compiler"
log "no compiler in the final image"

[ -n "$(podman image inspect --format '{{.Config.Healthcheck}}' "$IMAGE" | grep -v '^<nil>$' || true)" ] ||
  die "image has no HEALTHCHECK"
if out=$(pm healthcheck run "$CID" 2>&1); then
  log "HEALTHCHECK passes ${out:+($out)}"
else
  die "HEALTHCHECK failed: $out"
fi

t=$SECONDS
pm stop -t 20 "$CID" >/dev/null
STOP_S=$((SECONDS - t))
EXIT_CODE=$(podman inspect --format '{{.State.ExitCode}}' "$CID")
log "stopped by SIGTERM in $STOP_S s, exit code $EXIT_CODE"
[ "$EXIT_CODE" != 137 ] || die "the service ignored SIGTERM and was killed"

SIZE=$(podman image inspect --format '{{.Size}}' "$IMAGE")
BASE_SIZE=$(podman image inspect --format '{{.Size}}' "$BASE_IMAGE")
log "image $IMAGE: $((SIZE / 1000000)) MB (base $BASE_IMAGE: $((BASE_SIZE / 1000000)) MB, venv+app layers: $(((SIZE - BASE_SIZE) / 1000000)) MB)"
log "timings: build ${BUILD_S} s, /health after ${READY_S} s, total $((SECONDS - T0)) s"
STATUS=ok
