#!/usr/bin/env bash
# Latency of POST /v1/snapshots/assess at a fixed offered rate (default 200/s) on a fresh
# database, with the Rust client benches/assess_load.rs (built first, so its build is not
# measured).
#
#   benches/load/assess.sh [binary] [rate] [plant] [client options]
#     defaults: target/release/tdsteer, 200, single_track; client options: --no-store
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
bin="${1:-$here/../../target/release/tdsteer}"
rate="${2:-200}"
plant="${3:-single_track}"
shift $(($# < 3 ? $# : 3))
addr="${TDSTEER_BENCH_ADDR:-127.0.0.1:18083}"
seconds="${TDSTEER_BENCH_SECONDS:-30}"
(cd "$here/../.." && cargo bench --bench assess_load --no-run >/dev/null 2>&1)
. "$here/serve.sh"
start_service "$bin" "$addr"
echo "== machine: $(nproc) cores, $(lscpu | sed -n 's/^Model name: *//p'), load: $(cut -d' ' -f1-3 /proc/loadavg)"
(cd "$here/../.." && cargo bench --bench assess_load -- --addr "$addr" --rate "$rate" \
  --seconds "$seconds" --plant "$plant" "$@")
echo "== load after: $(cut -d' ' -f1-3 /proc/loadavg)"
if command -v sqlite3 >/dev/null; then
  echo "== stored rows: $(sqlite3 "$dir/bench.db" 'SELECT count(*) FROM assessments')"
fi
