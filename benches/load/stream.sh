#!/usr/bin/env bash
# Round-trip latency of WebSocket streams (GET /v1/sessions/{session}/stream) at a fixed
# rate per stream, with the committed load client benches/stream_load.rs: the service on a
# fresh database in a temporary directory, then the client with the given arguments.
#
#   benches/load/stream.sh [client arguments]      e.g. --streams 50 --rate 100 --seconds 30
#
# The service binary is target/release/tdsteer (TDSTEER_BENCH_BIN to override); the client
# is built with `cargo bench --no-run` and its CPU share is printed by the client itself.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$here/../.."
bin="${TDSTEER_BENCH_BIN:-$root/target/release/tdsteer}"
addr="${TDSTEER_BENCH_ADDR:-127.0.0.1:18082}"
client="$(cd "$root" && cargo bench --bench stream_load --no-run --message-format=json 2>/dev/null \
  | sed -n 's/.*"executable":"\([^"]*stream_load[^"]*\)".*/\1/p' | tail -1)"
[ -x "$client" ] || { echo "cannot build the load client" >&2; exit 1; }
. "$here/serve.sh"
start_service "$bin" "$addr"
echo "== machine: $(nproc) cores, $(lscpu | sed -n 's/^Model name: *//p'), load: $(cut -d' ' -f1-3 /proc/loadavg)"
"$client" --addr "$addr" "$@"
echo "== service: $(ps -o cputime= -p "$server") CPU time"
