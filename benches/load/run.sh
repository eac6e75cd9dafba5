#!/usr/bin/env bash
# Load test of POST /v1/snapshots/evaluate with wrk (Debian: apt-get install -y wrk).
#
#   benches/load/run.sh [binary]        default binary: target/release/tdsteer
#
# Starts the service on a fresh database in a temporary directory, then runs
#   1. saturation: wrk -t1 -c64, every evaluation stored before its answer;
#   2. half rate: 50 connections each pausing between requests so the offered load is about
#      half the saturated rate (Debian's wrk has no fixed-rate option; the pause is set from
#      phase 1's requests/s, and the report shows the rate actually reached).
# Prints wrk's reports with p50/p90/p99/p99.9 and, when sqlite3 exists, the stored row count.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
bin="${1:-$here/../../target/release/tdsteer}"
addr="${TDSTEER_BENCH_ADDR:-127.0.0.1:18080}"
duration="${TDSTEER_BENCH_DURATION:-20s}"
url="http://$addr/v1/snapshots/evaluate"
. "$here/serve.sh"
start_service "$bin" "$addr"
echo "== machine: $(nproc) cores, $(lscpu | sed -n 's/^Model name: *//p')"
echo "== warm-up"
wrk -t1 -c16 -d3s -s "$here/evaluate.lua" "$url" >/dev/null
echo "== saturation: wrk -t1 -c64 -d$duration --latency -s evaluate.lua"
saturated="$(wrk -t1 -c64 -d"$duration" --latency -s "$here/evaluate.lua" "$url")"
echo "$saturated"
rate="$(echo "$saturated" | sed -n 's/^Requests\/sec: *\([0-9.]*\).*/\1/p')"
pause_ms="$(awk -v r="$rate" 'BEGIN { p = int(50 * 1000 / (r / 2)); print (p < 1 ? 1 : p) }')"
echo "== half rate (~$(awk -v r="$rate" 'BEGIN { print int(r / 2) }')/s): wrk -t1 -c50 -d$duration --latency -s evaluate.lua -- $pause_ms"
wrk -t1 -c50 -d"$duration" --latency -s "$here/evaluate.lua" "$url" -- "$pause_ms"
if [ -z "${TDSTEER_BENCH_DATABASE:-}" ] && command -v sqlite3 >/dev/null; then
  echo "== stored rows: $(sqlite3 "$dir/bench.db" 'SELECT count(*) FROM evaluations')"
fi
