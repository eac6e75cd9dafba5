#!/usr/bin/env bash
# Issue 16's memory bound for fits: 8 concurrent fits of a 120 MB JSON body each, through
# the service, every one answered 201 (a fit over `--max-concurrent-fits` gets 503 with
# `Retry-After`, which each client honours before posting again), with the server's peak
# RSS (VmHWM).
#
#   benches/load/fit_concurrent.sh [binary] [dir]   defaults: target/release/tdsteer, target/long_drive
#
# The body: the first rows of the long drive's log (benches/long_drive.rs; generated as in
# fit_1m.sh) as a JSON log `{"environment": ..., "samples": [...]}` of about 120 MB.
#
# Environment: TDSTEER_BENCH_CLIENTS (8), TDSTEER_BENCH_BODY_MB (120), TDSTEER_BENCH_ADDR,
# TDSTEER_BENCH_SERVE_ARGS (more `serve` flags, e.g. `--fit-memory-budget 0`),
# TDSTEER_BENCH_RSS_OUT (a file to keep the server's VmRSS, sampled every 0.2 s, in; the
# server's log beside it, `.server.log` appended).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$here/../.."
bin="${1:-$root/target/release/tdsteer}"
data="${2:-$root/target/long_drive}"
addr="${TDSTEER_BENCH_ADDR:-127.0.0.1:18082}"
clients="${TDSTEER_BENCH_CLIENTS:-8}"
target_mb="${TDSTEER_BENCH_BODY_MB:-120}"
dir="$(mktemp -d)"
server=""
cleanup() {
  if [ -n "$server" ]; then
    kill "$server" 2>/dev/null || true
    wait "$server" 2>/dev/null || true
  fi
  rm -rf "$dir"
}
trap cleanup EXIT

if [ ! -s "$data/log.csv" ]; then
  (cd "$root" && TDSTEER_LONG_DRIVE_DIR="$data" cargo test --release --test it \
    long_drive::write -- --ignored --nocapture)
fi
# The JSON body, cut at the row where it reaches the target size.
{
  printf '{"environment": '
  cat "$data/environment.json"
  printf ', "samples": [\n'
  awk -F, -v limit="$((target_mb * 1000000))" '
    NR == 1 { for (i = 1; i <= NF; i++) name[i] = $i; next }
    {
      line = (NR > 2 ? ",\n" : "") "{"
      for (i = 1; i <= NF; i++) line = line (i > 1 ? ", " : "") "\"" name[i] "\": " $i
      line = line "}"
      size += length(line)
      if (size > limit) exit
      printf "%s", line
    }' "$data/log.csv"
  printf '\n]}\n'
} >"$dir/body.json"
echo "== machine: $(nproc) cores, $(lscpu | sed -n 's/^Model name: *//p'); $(uptime)"
echo "== body: $(du -m "$dir/body.json" | cut -f1) MB, $(grep -c '"t"' "$dir/body.json") rows; $clients clients"

# shellcheck disable=SC2086 # the extra flags are split on purpose
RUST_LOG="${RUST_LOG:-info}" "$bin" serve --addr "$addr" --database "sqlite://$dir/bench.db" \
  ${TDSTEER_BENCH_SERVE_ARGS:-} >"$dir/server.log" 2>&1 &
server=$!
for _ in $(seq 100); do
  curl -fsS "http://$addr/readyz" >/dev/null 2>&1 && break
  sleep 0.1
done
hwm() { sed -n 's/^VmHWM: *//p' "/proc/$server/status"; }
rss() { sed -n 's/^VmRSS:[[:space:]]*\([0-9]*\).*/\1/p' "/proc/$server/status"; }
echo "== server VmHWM before: $(hwm)"
# The server's resident set over the run, kB every 0.2 s.
(while kill -0 "$server" 2>/dev/null; do
  echo "$(date +%s.%N) $(rss)"
  sleep 0.2
done) >"$dir/rss.txt" 2>/dev/null &
sampler=$!
driver="$(curl -fsS -H 'content-type: application/json' -d '{"name": "load test"}' \
  "http://$addr/v1/drivers" | sed -n 's/.*"id" *: *"\([^"]*\)".*/\1/p')"
start=$(date +%s.%N)
pids=()
# Each client posts until it gets something other than 503, waiting the Retry-After the
# server sends (curl's own --retry gives up on a 503 answered before the upload ended).
client() {
  local i="$1" tries=0 code
  local t0
  t0=$(date +%s.%N)
  while :; do
    tries=$((tries + 1))
    code=$(curl -sS -o "$dir/fit-$i.json" -D "$dir/head-$i.txt" -w '%{http_code}' \
      -H 'content-type: application/json' --data-binary "@$dir/body.json" \
      "http://$addr/v1/drivers/$driver/fits" || echo 000)
    [ "$code" != 503 ] && break
    sleep "$(sed -n 's/^[Rr]etry-[Aa]fter: *\([0-9]*\).*/\1/p' "$dir/head-$i.txt" | head -1)"
  done
  echo "client $i: HTTP $code after $tries tries, $(echo "$(date +%s.%N) - $t0" | bc) s"
}
for i in $(seq "$clients"); do
  client "$i" >"$dir/client-$i.txt" &
  pids+=("$!")
done
wait "${pids[@]}" || true
end=$(date +%s.%N)
cat "$dir"/client-*.txt
echo "== all $clients in $(echo "$end - $start" | bc) s; 201s: $(cat "$dir"/client-*.txt | grep -c 'HTTP 201')"
# The per-request log line: `... route="/v1/drivers/{id}/fits" status=503 ...`.
echo "== 503s answered (server log): $(grep -a 'route="/v1/drivers/{id}/fits"' "$dir/server.log" | grep -ac ' status=503 ' || true)"
echo "== fit phases (server log):"
grep -a "fit phase timings" "$dir/server.log" | sed 's/^/   /' || true
echo "== memory given back after each fit (server log):"
grep -a "fit memory given back" "$dir/server.log" | sed 's/^.*drivers: /   /' || true
echo "== server VmHWM after: $(hwm); VmRSS now: $(rss) kB"
sleep 1
kill "$sampler" 2>/dev/null || true
wait "$sampler" 2>/dev/null || true
echo "== server VmRSS over the run: max $(awk '$2 > m { m = $2 } END { print m }' "$dir/rss.txt") kB, after the fits $(tail -1 "$dir/rss.txt" | cut -d' ' -f2) kB ($(wc -l <"$dir/rss.txt") samples)"
if [ -n "${TDSTEER_BENCH_RSS_OUT:-}" ]; then
  cp "$dir/rss.txt" "$TDSTEER_BENCH_RSS_OUT"
  cp "$dir/server.log" "$TDSTEER_BENCH_RSS_OUT.server.log"
fi
echo "== $(uptime)"
