#!/usr/bin/env bash
# Build the cgahand container image for real and check that it serves.
#
#   sudo scripts/docker-smoke.sh            (needs buildah and podman; Debian: apt-get
#                                            install buildah podman debootstrap)
#
# 1. Base image: pull python:3.11-slim; if the registry cannot be reached, debootstrap
#    a Debian bookworm root (python3, python3-venv) and import it as
#    localhost/cgahand-base:bookworm (cached for the next run).
# 2. buildah bud --isolation chroot --format docker --storage-driver vfs (docker format:
#    OCI images cannot carry a HEALTHCHECK).
# 3. Run the image (podman; if podman cannot start containers here, buildah run
#    --isolation chroot), as its non-root user, on a loopback port, and check /healthz,
#    the user id, an object upload and, when the server has /v1/validate, one frame,
#    stateless and in a session.
#
# The web assets' build stage needs a node image: NODE_IMAGE, or node:20-slim pulled.
#
# Environment: IMAGE (default localhost/cgahand:smoke), BASE_IMAGE (skip the pull /
# debootstrap), NODE_IMAGE, STORAGE_DRIVER (vfs), DEBIAN_MIRROR, SMOKE_PORT, PIP_INDEX_URL and
# PIP_CERT (passed to the build; PIP_CERT is a host file, mounted read-only).
# Not part of `make test`: it needs root, a network and several minutes.
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
IMAGE=${IMAGE:-localhost/cgahand:smoke}
DRIVER=${STORAGE_DRIVER:-vfs}
MIRROR=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
LOCAL_BASE=localhost/cgahand-base:bookworm
WORK=$(mktemp -d)
CONTAINER=""
SERVER_PID=""
WORKING_CONTAINER=""

log() { printf '\n== %s\n' "$*" >&2; }
die() { printf 'docker-smoke: %s\n' "$*" >&2; exit 1; }
need() { for tool in "$@"; do command -v "$tool" >/dev/null || die "needs $tool"; done; }

cleanup() {
    set +e
    [ -n "$CONTAINER" ] && podman --storage-driver "$DRIVER" rm -f "$CONTAINER" >/dev/null 2>&1
    [ -n "$SERVER_PID" ] && kill "$SERVER_PID" >/dev/null 2>&1 && wait "$SERVER_PID" 2>/dev/null
    [ -n "$WORKING_CONTAINER" ] && buildah --storage-driver "$DRIVER" rm "$WORKING_CONTAINER" >/dev/null 2>&1
    rm -rf "$WORK"
}
trap cleanup EXIT

free_port() {
    python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'
}

# http METHOD URL [JSON] -> prints "<status> <body>"
http() {
    python3 - "$@" <<'PY'
import sys, urllib.error, urllib.request
method, url = sys.argv[1], sys.argv[2]
data = sys.argv[3].encode() if len(sys.argv) > 3 else None
req = urllib.request.Request(url, data=data, method=method,
                             headers={"Content-Type": "application/json"} if data else {})
try:
    with urllib.request.urlopen(req, timeout=10) as r:
        print(r.status, r.read().decode())
except urllib.error.HTTPError as e:
    print(e.code, e.read().decode())
except OSError as e:
    print(0, e)
PY
}

wait_healthy() {  # wait_healthy BASE_URL SECONDS
    local deadline=$((SECONDS + $2))
    while [ "$SECONDS" -lt "$deadline" ]; do
        case "$(http GET "$1/healthz")" in "200 "*) return 0 ;; esac
        sleep 1
    done
    return 1
}

need buildah podman python3

# -- 1. base image ------------------------------------------------------------
BASE=${BASE_IMAGE:-}
if [ -z "$BASE" ]; then
    log "pulling python:3.11-slim"
    if buildah --storage-driver "$DRIVER" pull -q docker.io/library/python:3.11-slim >/dev/null; then
        BASE=docker.io/library/python:3.11-slim
    elif buildah --storage-driver "$DRIVER" inspect --type image "$LOCAL_BASE" >/dev/null 2>&1; then
        log "registry unreachable; using the cached $LOCAL_BASE"
        BASE=$LOCAL_BASE
    else
        need debootstrap tar
        log "registry unreachable; debootstrapping Debian bookworm from $MIRROR"
        debootstrap --variant=minbase --include=python3,python3-venv,ca-certificates \
            bookworm "$WORK/rootfs" "$MIRROR" >"$WORK/debootstrap.log" 2>&1 \
            || { tail -n 30 "$WORK/debootstrap.log" >&2; die "debootstrap failed"; }
        rm -rf "$WORK/rootfs/var/cache/apt/archives"/*.deb "$WORK/rootfs/var/lib/apt/lists"/*
        tar -C "$WORK/rootfs" -cf "$WORK/rootfs.tar" .
        podman --storage-driver "$DRIVER" import --change 'CMD ["python3"]' \
            "$WORK/rootfs.tar" "$LOCAL_BASE" >/dev/null
        rm -rf "$WORK/rootfs" "$WORK/rootfs.tar"
        BASE=$LOCAL_BASE
    fi
fi
log "base image: $BASE"
NODE=${NODE_IMAGE:-}
if [ -z "$NODE" ]; then
    log "pulling node:20-slim (the web assets' build stage)"
    buildah --storage-driver "$DRIVER" pull -q docker.io/library/node:20-slim >/dev/null \
        || die "cannot pull node:20-slim; set NODE_IMAGE to a local image with node 20+ and npm"
    NODE=docker.io/library/node:20-slim
fi

# -- 2. build -------------------------------------------------------------------
build_args=(--build-arg "BASE_IMAGE=$BASE" --build-arg "NODE_IMAGE=$NODE")
[ -n "${PIP_INDEX_URL:-}" ] && build_args+=(--build-arg "PIP_INDEX_URL=$PIP_INDEX_URL")
if [ -n "${PIP_CERT:-}" ]; then
    build_args+=(--volume "$PIP_CERT:/run/pip-ca.pem:ro" --build-arg PIP_CERT=/run/pip-ca.pem)
fi
log "building $IMAGE"
buildah --storage-driver "$DRIVER" bud --isolation chroot --format docker --layers=false \
    --pull=never "${build_args[@]}" -t "$IMAGE" -f "$ROOT/Dockerfile" "$ROOT"

config=$(buildah --storage-driver "$DRIVER" inspect --type image --format \
    '{{.Docker.Config.User}}|{{.Docker.Config.Healthcheck}}|{{.Docker.Config.ExposedPorts}}' \
    "$IMAGE")
log "image config: $config"
case "$config" in 0*|root*|"|"*) die "the image must run as a non-root user" ;; esac
case "$config" in *"/healthz"*) ;; *) die "the image has no HEALTHCHECK" ;; esac

# -- 3. run -------------------------------------------------------------------
PORT=${SMOKE_PORT:-$(free_port)}
BASE_URL="http://127.0.0.1:$PORT"
log "running on $BASE_URL"
if CONTAINER=$(podman --storage-driver "$DRIVER" run -d --rm --network host --ulimit host \
        -e "CGAHAND_PORT=$PORT" -e CGAHAND_HOST=127.0.0.1 "$IMAGE" 2>"$WORK/podman.err"); then
    RUNNER=podman
    uid=$(podman --storage-driver "$DRIVER" exec "$CONTAINER" id -u)
else
    log "podman cannot run containers here ($(tail -n 1 "$WORK/podman.err")); using buildah run"
    CONTAINER=""
    RUNNER=buildah
    WORKING_CONTAINER=$(buildah --storage-driver "$DRIVER" from --pull=never "$IMAGE")
    user=$(buildah --storage-driver "$DRIVER" inspect --type image --format '{{.Docker.Config.User}}' "$IMAGE")
    buildah --storage-driver "$DRIVER" run --isolation chroot --user "$user" \
        --env "CGAHAND_PORT=$PORT" --env CGAHAND_HOST=127.0.0.1 "$WORKING_CONTAINER" \
        -- cgahand serve >"$WORK/server.log" 2>&1 &
    SERVER_PID=$!
    uid=$(buildah --storage-driver "$DRIVER" run --isolation chroot --user "$user" \
        "$WORKING_CONTAINER" -- id -u)
fi
[ "$uid" != "0" ] || die "the server runs as root"
log "server user id: $uid ($RUNNER)"

if ! wait_healthy "$BASE_URL" 90; then
    [ -n "$CONTAINER" ] && podman --storage-driver "$DRIVER" logs "$CONTAINER" >&2
    [ -f "$WORK/server.log" ] && cat "$WORK/server.log" >&2
    die "/healthz did not answer within 90 s"
fi
log "/healthz ok"

result=$(http GET "$BASE_URL/readyz")
case "$result" in "200 "*) ;; *) die "/readyz: $result" ;; esac

result=$(http POST "$BASE_URL/v1/objects" \
    '{"name": "smoke box", "primitive": {"type": "box", "extents": [0.05, 0.05, 0.1]}}')
case "$result" in "201 "*) ;; *) die "object upload: $result" ;; esac
log "object upload ok: ${result:0:120}"

# The image's HEALTHCHECK command itself, run inside the image as its user.
if [ -n "$CONTAINER" ]; then
    podman --storage-driver "$DRIVER" healthcheck run "$CONTAINER" >/dev/null \
        || die "the image's HEALTHCHECK failed"
else
    mapfile -t hc_cmd < <(buildah --storage-driver "$DRIVER" inspect --type image "$IMAGE" \
        | python3 -c '
import json, sys
test = json.load(sys.stdin)["Docker"]["config"]["Healthcheck"]["Test"]
assert test[0] == "CMD", test
print("\n".join(test[1:]))')
    buildah --storage-driver "$DRIVER" run --isolation chroot --user "$user" \
        --env "CGAHAND_PORT=$PORT" "$WORKING_CONTAINER" -- "${hc_cmd[@]}" \
        || die "the image's HEALTHCHECK command failed"
fi
log "HEALTHCHECK ok"

case "$(http GET "$BASE_URL/openapi.json")" in
    *'"/v1/validate"'*)
        frame=$(python3 "$ROOT/scripts/smoke_frame.py" 2>/dev/null || true)
        if [ -n "$frame" ]; then
            result=$(http POST "$BASE_URL/v1/validate" "$frame")
            case "$result" in "200 "*) log "validated frame ok" ;; *) die "/v1/validate: $result" ;; esac
            # the same frame in a session (its engine in an engine worker process)
            objects=$(printf '%s' "$frame" | python3 -c 'import json, sys; print(json.dumps({"objects": json.load(sys.stdin)["objects"]}))')
            created=$(http POST "$BASE_URL/v1/sessions" "$objects")
            case "$created" in "201 "*) ;; *) die "/v1/sessions: $created" ;; esac
            sid=$(printf '%s' "${created#201 }" | python3 -c 'import json, sys; print(json.load(sys.stdin)["session_id"])')
            result=$(http POST "$BASE_URL/v1/sessions/$sid/frames" "$frame")
            case "$result" in "200 "*) log "session frame ok" ;; *) die "session frame: $result" ;; esac
        else
            log "no scripts/smoke_frame.py to build a frame; frame check skipped"
        fi
        ;;
    *) log "/v1/validate not in this build; frame check skipped" ;;
esac

log "docker smoke test passed ($IMAGE)"
