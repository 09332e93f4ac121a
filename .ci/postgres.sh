#!/usr/bin/env bash
# Start a throwaway PostgreSQL cluster for the tests and print its SQLAlchemy URL on stdout:
#   export LUMENFORCE_TEST_POSTGRES_URL="$(.ci/postgres.sh)"      # start
#   .ci/postgres.sh stop [DIR]                   # stop (default: the last cluster started)
# The cluster lives in a new temporary folder (or $LUMENFORCE_PG_DIR), listens on 127.0.0.1 at
# a free port, trusts local connections and has no data worth keeping. As root the server runs
# as the "postgres" user (PostgreSQL refuses to run as root). Exits 1 with a message on stderr
# when no PostgreSQL binaries are found, so the caller can run without the postgres tests.
set -euo pipefail

find_bin() {
  local name=$1 candidate
  if command -v "$name" >/dev/null 2>&1; then command -v "$name"; return 0; fi
  for candidate in /usr/lib/postgresql/*/bin/"$name"; do
    if [ -x "$candidate" ]; then echo "$candidate"; return 0; fi
  done
  return 1
}

PG_CTL=$(find_bin pg_ctl) || { echo "postgres.sh: pg_ctl not found" >&2; exit 1; }
INITDB=$(find_bin initdb) || { echo "postgres.sh: initdb not found" >&2; exit 1; }

as_owner() {  # run a command as the cluster's owner
  if [ "$(id -u)" -eq 0 ]; then runuser -u postgres -- "$@"; else "$@"; fi
}

STATE="${TMPDIR:-/tmp}/lumenforce-pg.last"  # the folder of the last cluster started

case "${1:-start}" in
  start) ;;
  stop)
    dir=${2:-$(cat "$STATE" 2>/dev/null || true)}
    if [ -z "$dir" ] || [ ! -d "$dir/data" ]; then
      echo "postgres.sh: no cluster to stop (${dir:-none recorded in $STATE})" >&2; exit 1
    fi
    as_owner "$PG_CTL" -D "$dir/data" -m fast -w stop >&2
    rm -rf "$dir"
    if [ "$(cat "$STATE" 2>/dev/null || true)" = "$dir" ]; then rm -f "$STATE"; fi
    exit 0 ;;
  *) echo "usage: postgres.sh [start | stop [DIR]]" >&2; exit 2 ;;
esac

if [ "$(id -u)" -eq 0 ] && ! id postgres >/dev/null 2>&1; then
  echo "postgres.sh: running as root and there is no 'postgres' user to run the server" >&2
  exit 1
fi

dir=${LUMENFORCE_PG_DIR:-$(mktemp -d "${TMPDIR:-/tmp}/lumenforce-pg.XXXXXX")}
mkdir -p "$dir"
if [ "$(id -u)" -eq 0 ]; then chown postgres "$dir"; fi
port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
user=lumenforce
as_owner "$INITDB" -D "$dir/data" -U "$user" -A trust -E UTF8 --no-instructions >"$dir/initdb.log" 2>&1 \
  || { echo "postgres.sh: initdb failed, see $dir/initdb.log" >&2; cat "$dir/initdb.log" >&2; exit 1; }
as_owner "$PG_CTL" -D "$dir/data" -l "$dir/server.log" -w -t 30 \
  -o "-c listen_addresses=127.0.0.1 -p $port -k $dir -c fsync=off" start >&2 \
  || { echo "postgres.sh: server did not start, see $dir/server.log" >&2; exit 1; }
echo "$dir" >"$STATE"
echo "postgres.sh: cluster in $dir (stop: .ci/postgres.sh stop $dir)" >&2
echo "postgresql+psycopg://$user@127.0.0.1:$port/postgres"
