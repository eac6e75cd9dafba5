#!/usr/bin/env bash
# A 1,000,000-row CSV log fitted through the service: POST /v1/drivers/{id}/fits, multipart
# `environment` (the spec JSON) + `samples` (CSV), timed by curl, with the server's peak
# resident set size (VmHWM of /proc/PID/status) before and after.
#
#   benches/load/fit_1m.sh [binary] [rows]   defaults: target/release/tdsteer, 1000000
#
# The log: driver 3 of Table 4 on the 90° turn at 30 km/h (14-DOF plant), simulated by the
# binary with 100 Hz trace rows, reduced to the eight log columns and repeated end to end
# (each copy's clock shifted past the previous one) up to `rows` rows. The service's fit
# includes the closed-loop replay on the plant over the log's whole duration (`rows` / 100 s).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
bin="${1:-$here/../../target/release/tdsteer}"
rows="${2:-1000000}"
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

cat >"$dir/env.json" <<'JSON'
{"builtin": "ninety_degree_turn", "speed_kmh": 30.0, "exit_length": 300.0, "duration": 60.0}
JSON
cat >"$dir/run.json" <<'JSON'
{"builtin": "ninety_degree_turn", "speed_kmh": 30.0, "exit_length": 300.0, "duration": 60.0,
 "trace_step": 0.01,
 "driver": {"sensitivity_gain": 0.92, "min_difficulty": 0.05, "max_steering_wheel_rate": 2.4609}}
JSON
"$bin" scenario run --out "$dir/run" "$dir/run.json" >/dev/null
awk -F, -v rows="$rows" '
  NR == 1 {
    for (i = 1; i <= NF; i++) col[$i] = i
    split("t x y yaw vx vy yaw_rate steering_wheel_angle", names, " ")
    for (k = 1; k <= 8; k++) {
      if (!(names[k] in col)) { print "trace lacks column " names[k] > "/dev/stderr"; exit 1 }
      idx[k] = col[names[k]]
    }
    next
  }
  { n++; for (k = 1; k <= 8; k++) v[n, k] = $(idx[k]) }
  END {
    print "t,x,y,yaw,vx,vy,yaw_rate,steering_wheel_angle"
    period = v[n, 1] - v[1, 1] + 0.01
    out = 0
    for (c = 0; out < rows; c++) {
      for (i = 1; i <= n && out < rows; i++) {
        printf "%.6f", v[i, 1] + c * period
        for (k = 2; k <= 8; k++) printf ",%s", v[i, k]
        printf "\n"
        out++
      }
    }
  }' "$dir/run/trace.csv" >"$dir/log.csv"
echo "== machine: $(nproc) cores, $(lscpu | sed -n 's/^Model name: *//p'); $(uptime)"
echo "== log: $(($(wc -l <"$dir/log.csv") - 1)) rows, $(du -m "$dir/log.csv" | cut -f1) MB"

"$bin" serve --addr "$addr" --database "sqlite://$dir/bench.db" >"$dir/server.log" 2>&1 &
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
  -F "environment=<$dir/env.json" -F "samples=@$dir/log.csv;type=text/csv" \
  "http://$addr/v1/drivers/$driver/fits"
echo "== server VmHWM after: $(hwm)"
echo "== result: $(head -c 600 "$dir/fit.json")"
echo "== $(uptime)"
