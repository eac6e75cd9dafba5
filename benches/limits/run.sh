#!/usr/bin/env bash
# The server's limits under slow and idle clients (docs/performance.md, "Slow and idle
# clients"): starts a release `tdsteer serve` on a temporary database, runs
# benches/limits/load.py against it, prints the figures and the machine's load.
#
#   benches/limits/run.sh slowloris   # 1,000 slowloris connections beside 1,000 req/s
#   benches/limits/run.sh slowloris-compiled   # the same with the compiled client
#                                              # benches/slowloris_load.rs (the server's tail,
#                                              # not the Python client's)
#   benches/limits/run.sh idle        # 5,000 idle connections, the server under nofile=1024
set -euo pipefail
cd "$(dirname "$0")/../.."
scenario="${1:-slowloris}"
# TDSTEER_BENCH_BIN: a server binary already built (the one `cargo test --release` links).
bin="${TDSTEER_BENCH_BIN:-}"
if [ -z "$bin" ]; then
    cargo build --release --bin tdsteer
    bin=target/release/tdsteer
fi
client=""
if [ "$scenario" = slowloris-compiled ]; then
    client="$(cargo bench --bench slowloris_load --no-run --message-format=json 2>/dev/null \
      | sed -n 's/.*"executable":"\([^"]*slowloris_load[^"]*\)".*/\1/p' | tail -1)"
    [ -x "$client" ] || { echo "cannot build the compiled client" >&2; exit 1; }
fi
work="$(mktemp -d)"
port="$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
# 65,536 descriptors for the slowloris case, or the shell's hard limit when that is lower
# (1,032 sockets need far fewer); 1,024 for the idle case.
hard="$(ulimit -Hn)"
limit=65536
[ "$hard" != unlimited ] && [ "$hard" -lt "$limit" ] && limit="$hard"
[ "$scenario" = idle ] && limit=1024
(
    ulimit -n "$limit"
    exec "$bin" serve --addr "127.0.0.1:$port" --database "sqlite://$work/l.db" \
        --header-read-timeout 10s
) >"$work/server.log" 2>&1 &
pid=$!
trap 'kill $pid 2>/dev/null || true; wait $pid 2>/dev/null || true; rm -rf "$work"' EXIT
for _ in $(seq 1 100); do
    python3 -c "import urllib.request,sys; urllib.request.urlopen(sys.argv[1], timeout=1)" \
        "http://127.0.0.1:$port/readyz" 2>/dev/null && break
    sleep 0.1
done
echo "load before: $(uptime)"
shift || true
if [ -n "$client" ]; then
    (ulimit -n "$limit"; "$client" --addr "127.0.0.1:$port" "$@")
else
    python3 benches/limits/load.py "$scenario" --port "$port" "$@"
fi
echo "load after: $(uptime)"
echo "server: nofile $limit; $(grep -c '"request"\|request_id' "$work/server.log" || true) log lines"
