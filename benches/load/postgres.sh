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
psql -Atc \
  "SELECT '== stored rows: ' || count(*) || ', bytes per row (table, TOAST, indexes): ' \
   || pg_total_relation_size('tdsteer.evaluations') / greatest(count(*), 1) \
   FROM tdsteer.evaluations" || true
