# Sourced by the load scripts: start the service BINARY on ADDR with a fresh database in a
# temporary directory, wait until /readyz answers, and stop it and remove the directory when
# the calling script exits. Sets `dir` (the temporary directory) and `server` (the PID).
# TDSTEER_BENCH_DATABASE, when set, is the `--database` instead (benches/load/postgres.sh).
#
#   . "$here/serve.sh"; start_service "$bin" "$addr"
start_service() {
  dir="$(mktemp -d)"
  "$1" serve --addr "$2" --database "${TDSTEER_BENCH_DATABASE:-sqlite://$dir/bench.db}" \
    >"$dir/server.log" 2>&1 &
  server=$!
  trap 'kill "$server" 2>/dev/null || true; wait "$server" 2>/dev/null || true; rm -rf "$dir"' EXIT
  for _ in $(seq 100); do
    curl -fsS "http://$2/readyz" >/dev/null 2>&1 && return 0
    sleep 0.1
  done
  echo "the service did not become ready on $2; its log:" >&2
  cat "$dir/server.log" >&2
  return 1
}
