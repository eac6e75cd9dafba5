#!/usr/bin/env bash
# Build the image and check it: size under 50 MB, the service answers /readyz, the
# healthcheck passes. Skips (exit 0, with a message) when no container engine is usable,
# as on the machine these files were written on; set TDSTEER_REQUIRE_DOCKER=1 to fail then.
#
#   docker/build.sh            # docker, else podman
#   ENGINE=podman docker/build.sh
set -euo pipefail
cd "$(dirname "$0")/.."

engine="${ENGINE:-}"
if [ -z "$engine" ]; then
    for candidate in docker podman; do
        if command -v "$candidate" >/dev/null 2>&1 && "$candidate" info >/dev/null 2>&1; then
            engine="$candidate"
            break
        fi
    done
fi
if [ -z "$engine" ]; then
    echo "docker/build.sh: no usable container engine (docker or podman): image not built" >&2
    [ "${TDSTEER_REQUIRE_DOCKER:-0}" = 1 ] && exit 1
    exit 0
fi

tag="${TAG:-tdsteer:check}"
"$engine" build -f docker/Dockerfile -t "$tag" .

bytes=$("$engine" image inspect "$tag" --format '{{.Size}}')
echo "image $tag: $((bytes / 1000000)) MB"
if [ "$bytes" -ge 50000000 ]; then
    echo "docker/build.sh: the image is over 50 MB" >&2
    exit 1
fi

name="tdsteer-check-$$"
# A read key made here (what `tdsteer keys new` prints): the image refuses to serve
# 0.0.0.0 without keys.
key="tdsk_$(head -c 32 /dev/urandom | od -An -tx1 | tr -d ' \n')"
line="read $(printf '%s' "$key" | sha256sum | cut -d' ' -f1) build-check"
"$engine" run -d --rm --name "$name" -p 127.0.0.1::8080 -e TDSTEER_API_KEYS="$line" "$tag" >/dev/null
trap '"$engine" rm -f "$name" >/dev/null 2>&1 || true' EXIT
port=$("$engine" port "$name" 8080/tcp | head -n 1 | sed 's/.*://')
for _ in $(seq 1 50); do
    if "$engine" exec "$name" /usr/local/bin/tdsteer healthcheck 2>/dev/null; then
        break
    fi
    sleep 0.2
done
"$engine" exec "$name" /usr/local/bin/tdsteer healthcheck
if command -v curl >/dev/null 2>&1; then
    curl -fsS "http://127.0.0.1:$port/readyz"
    echo
    curl -fsS -H "Authorization: Bearer $key" "http://127.0.0.1:$port/v1/jobs" >/dev/null
    if curl -fsS "http://127.0.0.1:$port/v1/jobs" >/dev/null 2>&1; then
        echo "docker/build.sh: the image answered a request without a key" >&2
        exit 1
    fi
fi
echo "docker/build.sh: $tag builds, serves and passes its healthcheck"
