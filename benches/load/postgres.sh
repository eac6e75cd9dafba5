#!/usr/bin/env bash
# The snapshot-endpoint load scripts against PostgreSQL (`serve --database postgres://…`):
# starts a PostgreSQL server of Debian's `postgresql` package in a temporary directory on
# port 15432 (as `nobody` when run as root: initdb refuses root), with its defaults for
# durability (fsync on; tdsteer sets synchronous_commit on for its connections), then runs
# SCRIPT (run.sh: wrk saturation then half rate; fixed_rate.sh: oha at a fixed rate) with
# TDSTEER_BENCH_DATABASE pointing at it, and prints the stored row count.
#
#   benches/load/postgres.sh run.sh [binary]
#   benches/load/postgres.sh fixed_rate.sh [binary] [rate]
#
# TDSTEER_BENCH_PG_OPTIONS adds server options, e.g. to see where a statement's time goes:
#   TDSTEER_BENCH_PG_OPTIONS="-c shared_preload_libraries=pg_stat_statements \
#     -c track_wal_io_timing=on" benches/load/postgres.sh run.sh
# then prints, at the end, the statements' calls and mean execution times and the WAL's
# syncs and their mean time.
#
# Always printed at the end: the commits (rows a commit: the writer's batch size) and the
# CPU time of the PostgreSQL server over the whole run (the postmaster, its live children
# and those it has reaped: the backends of the service, gone once it stopped), per 1,000
# stored rows; a figure that depends far less on the machine's load than the rates do.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
script="${1:?the load script to run, e.g. run.sh}"
shift
pgbin="${TDSTEER_PG_BIN:-$(ls -d /usr/lib/postgresql/*/bin | sort -V | tail -1)}"
port="${TDSTEER_BENCH_PG_PORT:-15432}"
pgdir="$(mktemp -d)"
as=()
if [ "$(id -u)" = 0 ]; then
  chown nobody "$pgdir"
  as=(runuser -u nobody --)
fi
echo bench-secret >"$pgdir/pw"
[ "$(id -u)" = 0 ] && chown nobody "$pgdir/pw"
"${as[@]}" "$pgbin/initdb" -D "$pgdir/data" -U tdsteer --pwfile "$pgdir/pw" \
  --auth scram-sha-256 -E UTF8 >/dev/null
"${as[@]}" "$pgbin/pg_ctl" -D "$pgdir/data" -l "$pgdir/log" -w \
  -o "-p $port -k $pgdir -c listen_addresses=127.0.0.1 ${TDSTEER_BENCH_PG_OPTIONS:-}" start >/dev/null
stop() {
  "${as[@]}" "$pgbin/pg_ctl" -D "$pgdir/data" -m fast -w stop >/dev/null || true
  rm -rf "$pgdir"
}
trap stop EXIT
url="postgres://tdsteer:bench-secret@127.0.0.1:$port/postgres"
psql() { PGPASSWORD=bench-secret "$pgbin/psql" -h 127.0.0.1 -p "$port" -U tdsteer -d postgres "$@"; }
statements=0
if [[ "${TDSTEER_BENCH_PG_OPTIONS:-}" == *pg_stat_statements* ]]; then
  psql -qAtc "CREATE EXTENSION IF NOT EXISTS pg_stat_statements" && statements=1
fi
echo "== PostgreSQL $("$pgbin/postgres" --version | awk '{print $3}'), fsync on, synchronous_commit on"
TDSTEER_BENCH_DATABASE="$url" "$here/$script" "$@"
if [ "$statements" = 1 ]; then
  echo "== statements by total time (calls, mean ms, rows a call):"
  psql -Atc "SELECT calls || ' | ' || round(mean_exec_time::numeric, 3) || ' | ' \
    || round(rows::numeric / greatest(calls, 1), 1) || ' | ' || left(regexp_replace(query, '\s+', ' ', 'g'), 90) \
    FROM pg_stat_statements ORDER BY total_exec_time DESC LIMIT 5" || true
  # wal_sync_time is 0 unless the options also have -c track_wal_io_timing=on.
  psql -Atc "SELECT '== WAL: ' || wal_sync || ' syncs, mean ' \
    || round((wal_sync_time / greatest(wal_sync, 1))::numeric, 3) || ' ms a sync; ' \
    || (SELECT xact_commit FROM pg_stat_database WHERE datname = 'postgres') || ' commits' \
    FROM pg_stat_wal" || true
fi
# The server's CPU time in clock ticks: /proc/PID/stat fields 14-17 (utime, stime, cutime,
# cstime) of the postmaster, 14-15 of each live child.
server_ticks() {
  local postmaster ticks child
  postmaster="$(head -1 "$pgdir/data/postmaster.pid")"
  ticks="$(awk '{ print $14 + $15 + $16 + $17 }' "/proc/$postmaster/stat")"
  for child in $(pgrep -P "$postmaster"); do
    ticks=$((ticks + $(awk '{ print $14 + $15 }' "/proc/$child/stat" 2>/dev/null || echo 0)))
  done
  echo "$ticks"
}
ticks="$(server_ticks || echo 0)"
psql -Atc "SELECT xact_commit, (SELECT count(*) FROM tdsteer.evaluations) \
  FROM pg_stat_database WHERE datname = 'postgres'" | tr '|' ' ' | {
  read -r commits rows
  awk -v c="$commits" -v r="$rows" -v t="$ticks" -v hz="$(getconf CLK_TCK)" 'BEGIN {
    printf "== commits: %d (%.1f stored rows a commit); PostgreSQL CPU: %.2f s, %.1f ms per 1,000 stored rows\n",
      c, r / (c > 0 ? c : 1), t / hz, t / hz * 1e6 / (r > 0 ? r : 1) }'
} || true
psql -Atc \
  "SELECT '== stored rows: ' || count(*) || ', bytes per row (table, TOAST, indexes): ' \
   || pg_total_relation_size('tdsteer.evaluations') / greatest(count(*), 1) \
   FROM tdsteer.evaluations" || true
