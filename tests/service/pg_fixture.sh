#!/usr/bin/env bash
# The PostgreSQL of one ctest run (a FIXTURES_SETUP / FIXTURES_CLEANUP pair, tests/service/CMakeLists.txt).
# Usage: pg_fixture.sh start|stop DIR PG_LOCAL
#   start: a fresh private server (scripts/pg_local.sh) in DIR/server; its URL goes to DIR/url. When it
#          cannot start (PostgreSQL not installed, say), DIR/url holds "error: ..." instead, and the
#          PostgreSQL cases fail with that message (the SQLite cases still run).
#   stop:  stops it.
set -uo pipefail
cmd=$1 dir=$2 pg_local=$3
case "$cmd" in
  start)
    bash "$pg_local" stop "$dir/server" >/dev/null 2>&1
    rm -rf "$dir" && mkdir -p "$dir"
    if url=$(bash "$pg_local" start "$dir/server" 2>"$dir/start.log"); then
      echo "$url" >"$dir/url"
    else
      echo "error: scripts/pg_local.sh could not start PostgreSQL 15 (run scripts/setup.sh): $(tail -n 3 "$dir/start.log" | tr '\n' ' ')" >"$dir/url"
    fi
    chmod 0600 "$dir/url"
    ;;
  stop) bash "$pg_local" stop "$dir/server" ;;
  *) echo "usage: pg_fixture.sh start|stop DIR PG_LOCAL" >&2; exit 2 ;;
esac
exit 0
