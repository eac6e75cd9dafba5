#!/usr/bin/env bash
# The 10,000 s log at 100 Hz (1,000,000 rows, one continuous closed-loop drive on a winding
# road: benches/long_drive.rs) fitted through the service: POST /v1/drivers/{id}/fits,
# multipart `environment` (the road's spec) + `samples` (CSV), timed by curl, with the
# server's peak resident set size (VmHWM of /proc/PID/status) before and after, and the
# fit's own phase timings from the server log.
#
#   benches/load/fit_1m.sh [binary] [dir]   defaults: target/release/tdsteer, target/long_drive
#
# The log is generated once into DIR (log.csv, environment.json) by the warm test binary:
#   TDSTEER_LONG_DRIVE_DIR=DIR cargo test --release --test it long_drive::write -- --ignored
# The closed-loop replay drives the log's first 600 s (the fit option closed_loop_max_seconds,
# which a JSON body's `options` can set; multipart uses the default).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$here/../.."
bin="${1:-$root/target/release/tdsteer}"
data="${2:-$root/target/long_drive}"
addr="${TDSTEER_BENCH_ADDR:-127.0.0.1:18081}"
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
echo "== machine: $(nproc) cores, $(lscpu | sed -n 's/^Model name: *//p'); $(uptime)"
echo "== log: $(($(wc -l <"$data/log.csv") - 1)) rows, $(du -m "$data/log.csv" | cut -f1) MB"

# The fit of the whole log outlasts the server's default request timeout (120 s) on a loaded
# machine: the bench's server allows it 15 minutes.
RUST_LOG="${RUST_LOG:-info}" "$bin" serve --addr "$addr" --database "sqlite://$dir/bench.db" \
  --request-timeout "${TDSTEER_BENCH_REQUEST_TIMEOUT:-900s}" >"$dir/server.log" 2>&1 &
server=$!
for _ in $(seq 100); do
  curl -fsS "http://$addr/readyz" >/dev/null 2>&1 && break
  sleep 0.1
done
hwm() { sed -n 's/^VmHWM: *//p' "/proc/$server/status"; }
echo "== server VmHWM before: $(hwm)"
driver="$(curl -fsS -H 'content-type: application/json' -d '{"name": "load test"}' \
  "http://$addr/v1/drivers" | sed -n 's/.*"id" *: *"\([^"]*\)".*/\1/p')"
curl -sS -o "$dir/fit.json" -w '== POST fit: HTTP %{http_code}, %{time_total} s total, upload %{size_upload} bytes\n' \
  -F "environment=<$data/environment.json" -F "samples=@$data/log.csv;type=text/csv" \
  "http://$addr/v1/drivers/$driver/fits"
echo "== server VmHWM after: $(hwm)"
echo "== fit phases (server log):"
grep -a "fit phase timings" "$dir/server.log" | sed 's/^/   /' || true
echo "== result: $(head -c 900 "$dir/fit.json")"
echo "== $(uptime)"
