#!/usr/bin/env bash
# Issue 16's retention bound: `serve --retain-evaluations 1000` under stored evaluations at
# about 9,000/s for 120 s (wrk with evaluate.lua, paced by its delay() hook: CONNECTIONS
# connections each pausing PAUSE ms between requests). Every second it samples the database
# file plus its WAL (bytes on disk, `du`, and the files' sizes) and the rows stored, and
# prints the largest; then wrk's rate, p50/p90/p99/p99.9 and its non-200 count.
#
#   benches/load/retention.sh [binary]      default: target/release/tdsteer
#   TDSTEER_BENCH_DURATION=120s TDSTEER_BENCH_CONNECTIONS=100 TDSTEER_BENCH_PAUSE_MS=10 \
#   TDSTEER_BENCH_KEEP=1000 benches/load/retention.sh
#
# Offered rate: about CONNECTIONS * 1000 / (PAUSE + latency) per second; wrk reports what was
# reached. Debian's wrk has no fixed-rate mode, and its latency is measured from each
# request's actual send (a stall delays the next requests rather than counting against
# them), so its p99 is a lower bound on what a fixed-rate client would see.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
bin="${1:-$here/../../target/release/tdsteer}"
addr="${TDSTEER_BENCH_ADDR:-127.0.0.1:18083}"
duration="${TDSTEER_BENCH_DURATION:-120s}"
connections="${TDSTEER_BENCH_CONNECTIONS:-100}"
pause="${TDSTEER_BENCH_PAUSE_MS:-10}"
keep="${TDSTEER_BENCH_KEEP:-1000}"
url="http://$addr/v1/snapshots/evaluate"
dir="$(mktemp -d)"
server=""
sampler=""
cleanup() {
  [ -n "$sampler" ] && kill "$sampler" 2>/dev/null || true
  if [ -n "$server" ]; then
    kill "$server" 2>/dev/null || true
    wait "$server" 2>/dev/null || true
  fi
  rm -rf "$dir"
}
trap cleanup EXIT

# TDSTEER_BENCH_KEEP=none: the same load without retention, for comparison.
retain=(--retain-evaluations "$keep")
[ "$keep" = none ] && retain=()
RUST_LOG="${RUST_LOG:-info}" "$bin" serve --addr "$addr" --database "sqlite://$dir/bench.db" \
  "${retain[@]}" >"$dir/server.log" 2>&1 &
server=$!
for _ in $(seq 100); do
  curl -fsS "http://$addr/readyz" >/dev/null 2>&1 && break
  sleep 0.1
done
echo "== machine: $(nproc) cores, $(lscpu | sed -n 's/^Model name: *//p'); load: $(cut -d' ' -f1-3 /proc/loadavg)"
echo "== serve --retain-evaluations $keep; wrk -t1 -c$connections -d$duration, pause ${pause} ms"

# One line a second: seconds, kB on disk (du) of the database and WAL, their sizes in bytes,
# rows stored.
sample() {
  local t=0
  while sleep 1; do
    t=$((t + 1))
    local kb bytes rows
    kb=$(du -k -c "$dir"/bench.db "$dir"/bench.db-wal 2>/dev/null | tail -1 | cut -f1)
    bytes=$(stat -c %s "$dir"/bench.db "$dir"/bench.db-wal 2>/dev/null | awk '{ s += $1 } END { print s }')
    rows=$(sqlite3 -readonly "file:$dir/bench.db?mode=ro" 'SELECT count(*) FROM evaluations' 2>/dev/null || echo '?')
    echo "$t $kb $bytes $rows"
  done
}
sample >"$dir/samples.txt" &
sampler=$!
wrk -t1 -c"$connections" -d"$duration" --latency -s "$here/evaluate.lua" "$url" -- "$pause" \
  | tee "$dir/wrk.txt"
kill "$sampler" 2>/dev/null || true
sampler=""
echo "== load after: $(cut -d' ' -f1-3 /proc/loadavg)"
awk '
  { if ($2 > kb) kb = $2; if ($3 > bytes) bytes = $3; if ($4 != "?" && $4 > rows) rows = $4; n++ }
  END {
    printf "== %d samples: largest database + WAL %.1f MB on disk (du), %.1f MB file sizes; most rows seen %d\n",
      n, kb / 1024, bytes / 1e6, rows
  }' "$dir/samples.txt"
echo "== last samples (s, kB du, bytes, rows):"
tail -3 "$dir/samples.txt" | sed 's/^/   /'
echo "== WAL file at the end: $(stat -c %s "$dir/bench.db-wal" 2>/dev/null || echo 0) bytes; database $(stat -c %s "$dir/bench.db") bytes"
echo "== server log: $(grep -c 'retention' "$dir/server.log" || true) retention lines, $(grep -c ' WARN \| ERROR ' "$dir/server.log" || true) warnings or errors"
grep -a ' WARN \| ERROR ' "$dir/server.log" | head -5 || true
