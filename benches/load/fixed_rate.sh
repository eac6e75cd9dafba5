#!/usr/bin/env bash
# Latency of POST /v1/snapshots/evaluate at a fixed offered rate, with oha
# (`cargo install oha`), which paces requests at -q per second and, with
# --latency-correction, measures from each request's scheduled start (no coordinated
# omission: a stalled server is charged for the requests it delayed).
#
#   benches/load/fixed_rate.sh [binary] [rate]   defaults: target/release/tdsteer, half of
#                                                 the saturated rate measured first with wrk
#
# With a rate, the saturation run is skipped unless TDSTEER_BENCH_SATURATE=1 (the fixed rate
# then runs on the database and disk the saturation left behind).
#
# Starts the service on a fresh database in a temporary directory; the body is the
# benchmark snapshot of evaluate.lua (four obstacles, two road edges, stored), one session.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
bin="${1:-$here/../../target/release/tdsteer}"
addr="${TDSTEER_BENCH_ADDR:-127.0.0.1:18081}"
duration="${TDSTEER_BENCH_DURATION:-30s}"
url="http://$addr/v1/snapshots/evaluate"
. "$here/serve.sh"
start_service "$bin" "$addr"
# The body: evaluate.lua's template with a fixed session and time.
sed -n '/^local template = \[\[/,/^\]\]/p' "$here/evaluate.lua" | sed '1d;$d' \
  | sed 's/bench-%d/bench-oha/; s/"time":%d/"time":1/; s/"store":%s/"store":true/' \
  | tr -d '\n' >"$dir/body.json"
echo "== machine: $(nproc) cores, $(lscpu | sed -n 's/^Model name: *//p'), load: $(cut -d' ' -f1-3 /proc/loadavg)"
wrk -t1 -c16 -d3s -s "$here/evaluate.lua" "$url" >/dev/null
rate="${2:-}"
if [ -z "$rate" ] || [ "${TDSTEER_BENCH_SATURATE:-0}" = 1 ]; then
  echo "== saturation: wrk -t1 -c64 -d$duration --latency -s evaluate.lua"
  saturated="$(wrk -t1 -c64 -d"$duration" --latency -s "$here/evaluate.lua" "$url")"
  echo "$saturated"
  half="$(echo "$saturated" | sed -n 's/^Requests\/sec: *\([0-9.]*\).*/\1/p' | awk '{ print int($1 / 2) }')"
  rate="${rate:-$half}"
fi
echo "== fixed rate $rate/s: oha -z $duration -q $rate -c 50 --latency-correction"
# --redirect 0: oha 1.10 follows a `Location` header whatever the status, and the stored
# evaluation's 200 carries one (its own URL), so it would POST there and count the 405.
oha --no-tui -z "$duration" -q "$rate" -c 50 --latency-correction --redirect 0 -m POST \
  -T application/json -D "$dir/body.json" "$url"
if command -v sqlite3 >/dev/null; then
  echo "== stored rows: $(sqlite3 "$dir/bench.db" 'SELECT count(*) FROM evaluations')"
fi
