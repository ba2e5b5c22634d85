#!/usr/bin/env bash
# Build the Dockerfile with podman, run the image, and check it from outside: /healthz, /readyz,
# a localize job, gRPC health, the image's HEALTHCHECK, that it runs as a non-root user; print
# the image's size and the build times. Exits non-zero when a check fails.
#
# No registry needed: when the official base images cannot be pulled, equivalent ones are made
# locally — Debian bookworm by debootstrap from Debian's packages, and a build image from that
# plus gcc/make, the host's Rust toolchain (`rustc --print sysroot`) and the host's extra CA
# certificates (/usr/local/share/ca-certificates). They are kept in
# podman's store, so the next run starts at the build.
#
# Environment: IMAGE (tag to build, default localhost/magtensor:<version>), PORT (host port,
# default 18080), BUILD_IMAGE / RUNTIME_IMAGE (skip the pull-or-make step), DEBIAN_MIRROR.
# Needs root (podman and debootstrap); installs podman, buildah, runc and debootstrap with apt
# when they are missing.
set -euo pipefail
cd "$(dirname "$0")/.."

VERSION=$(sed -n 's/^version = "\(.*\)"/\1/p' Cargo.toml | head -n1)
IMAGE="${IMAGE:-localhost/magtensor:$VERSION}"
PORT="${PORT:-18080}"
DEBIAN_MIRROR="${DEBIAN_MIRROR:-http://deb.debian.org/debian}"
NAME="magtensor-check-$$"
# The machine's cgroups are a v1/v2 hybrid and some rlimits cannot be raised: runc with cgroupfs,
# explicit limits, chroot isolation for the build's RUN steps.
RUN_FLAGS=(--runtime runc --cgroup-manager cgroupfs)
LIMITS=(--ulimit nofile=1024:1024 --ulimit nproc=1024:1024)

need() { command -v "$1" >/dev/null 2>&1; }
if ! need podman || ! need runc || ! need debootstrap; then
  echo "== installing podman, buildah, runc, debootstrap (apt)"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq podman buildah runc debootstrap >/dev/null
fi

# The host's binary asks the container's gRPC health service from outside.
cargo build --release --quiet --bin magtensor

work=$(mktemp -d /tmp/magtensor-container.XXXXXX)
cleanup() {
  podman "${RUN_FLAGS[@]}" rm -f "$NAME" >/dev/null 2>&1 || true
  rm -rf "$work"
}
trap cleanup EXIT

# A Debian bookworm minbase root filesystem, made once per run when a base image is needed.
rootfs() {
  if [ ! -d "$work/rootfs" ]; then
    echo "== debootstrap --variant=minbase bookworm ($DEBIAN_MIRROR)" >&2
    debootstrap --variant=minbase bookworm "$work/rootfs" "$DEBIAN_MIRROR" >"$work/debootstrap.log" 2>&1 \
      || { tail -n 20 "$work/debootstrap.log" >&2; exit 1; }
  fi
}

# Strip what a runtime image does not need (the official slim image drops the same).
slim() {
  rm -rf "$1"/var/lib/apt/lists/* "$1"/var/cache/apt/*.bin "$1"/var/cache/apt/archives/*.deb \
    "$1"/usr/share/doc/* "$1"/usr/share/man/* "$1"/usr/share/info/* "$1"/var/log/*.log
}

runtime_image() {
  local official=docker.io/library/debian:bookworm-slim local=localhost/magtensor-base/debian:bookworm-minbase
  if podman pull -q "$official" >/dev/null 2>&1; then echo "$official"; return; fi
  if ! podman image exists "$local"; then
    rootfs
    cp -a "$work/rootfs" "$work/runtime"
    slim "$work/runtime"
    tar -C "$work/runtime" -c . | podman import -q --change 'CMD ["/bin/bash"]' - "$local" >/dev/null
    echo "   made $local" >&2
  fi
  echo "$local"
}

build_image() {
  local official=docker.io/library/rust:1.95-slim-bookworm
  if podman pull -q "$official" >/dev/null 2>&1; then echo "$official"; return; fi
  local sysroot rust_version local
  sysroot=$(rustc --print sysroot)
  rust_version=$(rustc --version | awk '{print $2}')
  local="localhost/magtensor-base/rust:$rust_version-bookworm"
  if ! podman image exists "$local"; then
    rootfs
    cp -a "$work/rootfs" "$work/build"
    echo "== apt-get install gcc libc6-dev make ca-certificates (in the build root)" >&2
    chroot "$work/build" /bin/sh -c 'apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends gcc libc6-dev make ca-certificates' >"$work/apt.log" 2>&1 \
      || { tail -n 20 "$work/apt.log" >&2; exit 1; }
    # The host's own trust anchors (a TLS-inspecting proxy's CA, say), so that cargo in the
    # build stage reaches crates.io the way the host does.
    if compgen -G "/usr/local/share/ca-certificates/*.crt" >/dev/null; then
      cp /usr/local/share/ca-certificates/*.crt "$work/build/usr/local/share/ca-certificates/"
      chroot "$work/build" update-ca-certificates >/dev/null 2>&1
    fi
    echo "== the host's Rust $rust_version ($sysroot: bin, lib) into /usr/local/rust" >&2
    mkdir -p "$work/build/usr/local/rust" "$work/build/usr/local/cargo"
    cp -a "$sysroot/bin" "$sysroot/lib" "$work/build/usr/local/rust/"
    slim "$work/build"
    tar -C "$work/build" -c . | podman import -q \
      --change 'ENV CARGO_HOME=/usr/local/cargo' \
      --change 'ENV PATH=/usr/local/cargo/bin:/usr/local/rust/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
      --change 'CMD ["/bin/bash"]' - "$local" >/dev/null
    echo "   made $local" >&2
  fi
  echo "$local"
}

t0=$(date +%s)
BUILD_IMAGE="${BUILD_IMAGE:-$(build_image)}"
RUNTIME_IMAGE="${RUNTIME_IMAGE:-$(runtime_image)}"
t1=$(date +%s)
echo "== podman build $IMAGE (build stage $BUILD_IMAGE, runtime $RUNTIME_IMAGE)"
# --format docker keeps the HEALTHCHECK (OCI image config has no such field).
podman build --isolation=chroot --format docker --pull=never \
  --build-arg BUILD_IMAGE="$BUILD_IMAGE" --build-arg RUNTIME_IMAGE="$RUNTIME_IMAGE" \
  --build-arg VERSION="$VERSION" -t "$IMAGE" . >"$work/build.log" 2>&1 \
  || { tail -n 40 "$work/build.log" >&2; exit 1; }
t2=$(date +%s)

echo "== podman run $IMAGE on 127.0.0.1:$PORT"
# The image's HEALTHCHECK runs every 10 s where podman has systemd timers; this machine has no
# systemd, so the timer is off and the check is run by hand below (`podman healthcheck run`).
podman "${RUN_FLAGS[@]}" run -d --name "$NAME" "${LIMITS[@]}" --read-only --health-interval disable \
  -p "127.0.0.1:$PORT:8080" "$IMAGE" serve --shutdown-delay 1 >/dev/null 2>"$work/run.err" \
  || { cat "$work/run.err" >&2; exit 1; }
base="http://127.0.0.1:$PORT"
up=0
for _ in $(seq 1 100); do
  if curl -fsS -o /dev/null "$base/healthz" 2>/dev/null; then up=1; break; fi
  sleep 0.1
done
[ "$up" = 1 ] || { echo "FAIL: /healthz did not answer" >&2; podman logs "$NAME" >&2; exit 1; }

fail=0
check() { # check NAME COMMAND...: run it, print ok/FAIL.
  local what=$1; shift
  if out=$("$@" 2>&1); then echo "ok    $what"; else echo "FAIL  $what: $out"; fail=1; fi
}
code() { curl -s -o /dev/null -w '%{http_code}' "$@"; }
check "/healthz answers 200" test "$(code "$base/healthz")" = 200
check "/readyz answers 200" test "$(code "$base/readyz")" = 200
job=$(curl -sS -H 'content-type: application/json' --data-binary @examples/localize.json "$base/v1/localize")
check "a localize job (examples/localize.json) answers estimates" \
  python3 -c 'import json,sys; e=json.loads(sys.argv[1])["estimates"]; assert e and all(x["status"] in ("ok","uncertain") for x in e), e' "$job"
check "gRPC health (grpc.health.v1, magtensor.v1.MagtensorService) is SERVING, from the host" \
  ./target/release/magtensor health --grpc --addr "127.0.0.1:$PORT" --service magtensor.v1.MagtensorService
check "the image's HEALTHCHECK (magtensor health) passes inside" \
  podman "${RUN_FLAGS[@]}" healthcheck run "$NAME"
uid=$(podman "${RUN_FLAGS[@]}" exec "$NAME" id -u)
check "the server runs as a non-root user (uid $uid)" test "$uid" != 0
check "the root filesystem is read-only" \
  test "$(podman "${RUN_FLAGS[@]}" exec "$NAME" sh -c 'touch /probe 2>/dev/null && echo writable || echo read-only')" = read-only
t3=$(date +%s)
podman "${RUN_FLAGS[@]}" stop -t 10 "$NAME" >/dev/null 2>>"$work/run.err"
status=$(podman inspect --format '{{.State.ExitCode}}' "$NAME")
check "SIGTERM stops it cleanly (exit $status)" test "$status" = 0

size=$(podman image inspect --format '{{.Size}}' "$IMAGE")
base_size=$(podman image inspect --format '{{.Size}}' "$RUNTIME_IMAGE")
python3 - "$IMAGE" "$size" "$RUNTIME_IMAGE" "$base_size" "$((t1 - t0))" "$((t2 - t1))" "$((t3 - t2))" <<'PY'
import json, sys
image, size, runtime, base_size, bases_s, build_s, checks_s = sys.argv[1:]
print(json.dumps({
    "image": image, "image_bytes": int(size), "image_mb": round(int(size) / 1e6, 1),
    "runtime_base": runtime, "runtime_base_mb": round(int(base_size) / 1e6, 1),
    "base_images_s": int(bases_s), "build_s": int(build_s), "run_and_checks_s": int(checks_s),
}))
PY
[ "$fail" = 0 ] || { echo "container checks failed" >&2; podman logs "$NAME" 2>&1 | tail -n 20 >&2; exit 1; }
echo "container checks passed"
