#!/usr/bin/env bash
# Benchmarks: builds in Release (build-release/) and prints one table, with the machine it ran on.
# Not part of the tests. Every server it starts binds 127.0.0.1 only and stops by itself.
#
# Usage: bash scripts/bench.sh
# Environment:
#   WIKAF_BENCH_BUILD_DIR   build tree (default build-release/ in the source tree)
#   WIKAF_BENCH_JOBS        build jobs (default: nproc)
#   WIKAF_BENCH_QUICK=1     shorter runs (1 s per HTTP configuration, 8 s WebSocket windows)
#   WIKAF_BENCH_WS          WebSocket session counts (default 1000,5000,10000; a count above what the
#                           open-file limit allows is reported as skipped)
#   WIKAF_BENCH_PREFILTER   prefilter of the service runs (default: the service's own default, the
#                           knowledge base); the column "pass-through" repeats them with
#                           --prefilter pass-through
#   WIKAF_BENCH_PASS_THROUGH=0  no pass-through column (half the service runs' time)
#   WIKAF_BENCH_SYNCHRONOUS full|normal: SQLite durability of the service runs (default full)
#   WIKAF_BENCH_EDGE_S      the front-door rows' measuring window, s (default 20; 5 with QUICK); they
#                           run the service's default prefilter, the knowledge base
#   WIKAF_BENCH_CLUSTER=0   no cluster rows (scripts/bench_cluster.sh: 1, 2, 3 nodes on PostgreSQL
#                           behind HAProxy, a 10-minute fault-free run (1 minute with QUICK), and
#                           the failover times; about 25 minutes)
#   WIKAF_BENCH_FAILOVER    sessions,epochs of the failover rows (default 1000,1800; 200,300 with QUICK)
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build=${WIKAF_BENCH_BUILD_DIR:-$here/build-release}
jobs=${WIKAF_BENCH_JOBS:-$(nproc 2>/dev/null || echo 2)}

# The packages: scripts/setup.sh installs them (and builds build/) only when something is missing.
if ! command -v cmake >/dev/null 2>&1 || [ ! -f /usr/include/httplib.h ] || [ ! -f /usr/include/clips/clips.h ] ||
   [ ! -f /usr/include/sqlite3.h ] || [ ! -d /usr/include/boost/beast ] || [ ! -d /usr/include/eigen3 ] ||
   [ ! -f /usr/include/nlohmann/json.hpp ]; then
  "$here/scripts/setup.sh" RelWithDebInfo >/dev/null
fi

mkdir -p "$build"
build_log="$build/bench-build.log"
if ! { cmake -S "$here" -B "$build" -DCMAKE_BUILD_TYPE=Release -DWIKAF_WITH_CLIPS=ON &&
       cmake --build "$build" -j"$jobs" --target wikaf wikaf_bench_engine wikaf_bench_storage wikaf_bench_service \
         wikaf_bench_echo_server wikaf_bench_codec wikaf_bench_edge wikaf_cluster_client wikaf_bench_failover; } \
       >"$build_log" 2>&1; then
  tail -n 40 "$build_log" >&2
  echo "bench: the Release build failed (log: $build_log)" >&2
  exit 1
fi
have_prefilter_bench=0  # built only with the CLIPS prefilter
if cmake --build "$build" -j"$jobs" --target wikaf_bench_prefilter >>"$build_log" 2>&1; then have_prefilter_bench=1; fi

# One socket per WebSocket session on each side: raise the open-file limit as far as allowed.
ulimit -n "$(ulimit -Hn)" 2>/dev/null || true

http_s=4 ws_s=20 storage_s=3 edge_s=20 cluster_s=20 failover=1000,1800 fault_free_s=600
if [ "${WIKAF_BENCH_QUICK:-0}" = 1 ]; then
  http_s=1 ws_s=8 storage_s=1 edge_s=5 cluster_s=5 failover=200,300 fault_free_s=60
fi
failover=${WIKAF_BENCH_FAILOVER:-$failover}
edge_s=${WIKAF_BENCH_EDGE_S:-$edge_s}
ws_counts=${WIKAF_BENCH_WS:-1000,5000,10000}
prefilter=${WIKAF_BENCH_PREFILTER:-}
synchronous=${WIKAF_BENCH_SYNCHRONOUS:-full}
notes="$build/bench-notes.log"
: >"$notes"

cpu=$(grep -m1 '^model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ *//')
mem=$(awk '/^MemTotal/ {printf "%.0f GiB", $2 / 1048576}' /proc/meminfo)
fs=$(df -T "${TMPDIR:-/tmp}" 2>/dev/null | awk 'NR == 2 {print $2}')
commit=$(git -C "$here" rev-parse --short HEAD 2>/dev/null || echo unknown)
echo "WiKaF benchmarks, $(date -u '+%Y-%m-%d %H:%M UTC'), commit $commit"
echo "Machine: $(nproc) cores, $cpu, $mem, $(uname -sr); temp files on ${fs:-?}; load average at start $(cut -d' ' -f1-3 /proc/loadavg)"
echo "Service runs: wikaf serve on 127.0.0.1:0, temporary SQLite database, synchronous=$synchronous, prefilter ${prefilter:-of the default (the knowledge base)},"
echo "the default threads (2 I/O, 32 handlers); load generators on the same machine. Column \"pass-through\": the same service rows"
echo "with --prefilter pass-through, run after the default ones (\"-\": not repeated)."
echo "Build: Release (-O3), $build."
echo
echo "| area | what | result | pass-through | target |"
echo "|---|---|---|---|---|"
# The tools print "| area | what | result | target |"; rows without a pass-through run get "-".
four_to_five() { awk -F'|' 'NF == 6 { printf "|%s|%s|%s| - |%s|\n", $2, $3, $4, $5; next } { print }'; }
{
"$build/tests/bench/wikaf_bench_engine" 2>>"$notes"
if [ "$have_prefilter_bench" = 1 ]; then
  "$build/tests/clips/wikaf_bench_prefilter" "$here/rules" 100000 2>>"$notes" | awk '
    /^ *median/ { printf "| knowledge base | CLIPS prefilter alone, full epoch (wikaf_bench_prefilter) | median %s us, p99 %s us | - |\n", $2, $8 }'
fi
"$build/tests/bench/wikaf_bench_codec" "$storage_s" 2>>"$notes"
"$build/tests/bench/wikaf_bench_storage" "$storage_s" "$synchronous" 2>>"$notes"
} | four_to_five
service_runs() {
  "$build/tests/bench/wikaf_bench_service" --seconds "$http_s" --ws "$ws_counts" --ws-seconds "$ws_s" \
    --synchronous "$synchronous" "$@" 2>>"$notes"
}
default_rows="$build/bench-service-default.md" pass_rows="$build/bench-service-pass-through.md"
: >"$pass_rows"
if [ -n "$prefilter" ]; then service_runs --prefilter "$prefilter" >"$default_rows"; else service_runs >"$default_rows"; fi
if [ "${WIKAF_BENCH_PASS_THROUGH:-1}" = 1 ] && [ "$prefilter" != pass-through ]; then
  service_runs --prefilter pass-through >"$pass_rows"
fi
# One row per (area, what): the default's result, the pass-through run's beside it.
awk -F'|' 'FILENAME == ARGV[1] { if (NF == 6) pass[$2 "|" $3] = $4; next }
  NF == 6 { p = ($2 "|" $3) in pass ? pass[$2 "|" $3] : " - "; printf "|%s|%s|%s|%s|%s|\n", $2, $3, $4, p, $5; next }
  { print }' "$pass_rows" "$default_rows"
{
"$build/tests/bench/wikaf_bench_edge" --seconds "$edge_s" 2>>"$notes"
if command -v python3 >/dev/null 2>&1 && command -v openssl >/dev/null 2>&1; then
  python3 "$here/scripts/tls_memory.py" "$build/server/wikaf" 1000 2>>"$notes"
fi
# The largest WebSocket count again over TLS (wss, an ECDSA P-256 certificate made here): memory
# per session with TLS, the capacity issue's figure.
if command -v openssl >/dev/null 2>&1; then
  tls_dir=$(mktemp -d)
  if openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -days 1 -subj /CN=127.0.0.1 \
       -keyout "$tls_dir/key.pem" -out "$tls_dir/cert.pem" >/dev/null 2>&1; then
    "$build/tests/bench/wikaf_bench_service" --skip-http --skip-storage --ws "${ws_counts##*,}" --ws-seconds "$ws_s" \
      --synchronous "$synchronous" --tls-cert "$tls_dir/cert.pem" --tls-key "$tls_dir/key.pem" 2>>"$notes" |
      grep -v 'storage writer'
  fi
  rm -rf "$tls_dir"
fi
if [ "${WIKAF_BENCH_CLUSTER:-1}" = 1 ]; then
  bash "$here/scripts/bench_cluster.sh" "$build" "$cluster_s" "${failover%,*}" "${failover#*,}" "$fault_free_s" \
    2>>"$notes"
fi
} | four_to_five
echo
echo "Notes (stderr of the runs): $notes"
