#!/usr/bin/env bash
# Snapshot evaluations while a batch job saturates the workers (wrk from Debian).
#
#   benches/load/jobs_saturated.sh [binary]     default binary: target/release/tdsteer
#
# Starts the service on a fresh database with the default workers (cores - 1), submits
# Table 1 as one max-speed job at 0.25 km/h (20 cells x 921 speeds: the scans keep
# every core busy for far longer than the measurement), then offers about 1,000 stored
# evaluations/s to POST /v1/snapshots/evaluate (30 connections, each pausing 25 ms)
# and prints wrk's report with p50/p90/p99/p99.9. The job's progress before and after
# shows it was running during the whole measurement. A first phase without the job gives
# the baseline. TDSTEER_BENCH_STORE=false (evaluate.lua) leaves the database out.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
bin="${1:-$here/../../target/release/tdsteer}"
addr="${TDSTEER_BENCH_ADDR:-127.0.0.1:18081}"
duration="${TDSTEER_BENCH_DURATION:-20s}"
. "$here/serve.sh"
start_service "$bin" "$addr"
echo "== machine: $(nproc) cores, $(lscpu | sed -n 's/^Model name: *//p'), load $(cut -d' ' -f1-3 /proc/loadavg)"
echo "== baseline, no job: wrk -t1 -c30 -d$duration --latency -s evaluate.lua -- 25"
wrk -t1 -c30 -d"$duration" --latency -s "$here/evaluate.lua" \
  "http://$addr/v1/snapshots/evaluate" -- 25 | grep -E '^(Requests/sec|non-200|p[0-9])'
job="$(curl -fsS -X POST -H 'content-type: application/json' "http://$addr/v1/jobs" -d '{
  "max_speed": {"base": {"builtin": "tight_gap"},
                "vary": {"gap": [0.2, 0.4, 0.6, 0.9], "dx": [20, 30, 40, 50, 60]},
                "min_kmh": 20, "max_kmh": 250, "resolution_kmh": 0.25}}')"
id="$(echo "$job" | sed -n 's/.*"id":"\([^"]*\)".*/\1/p')"
sleep 2
echo "== job before: $(curl -fsS "http://$addr/v1/jobs/$id")"
echo "== paced ~1000/s while saturated: wrk -t1 -c30 -d$duration --latency -s evaluate.lua -- 25"
wrk -t1 -c30 -d"$duration" --latency -s "$here/evaluate.lua" \
  "http://$addr/v1/snapshots/evaluate" -- 25
echo "== job after: $(curl -fsS "http://$addr/v1/jobs/$id")"
echo "== load: $(cat /proc/loadavg)"
