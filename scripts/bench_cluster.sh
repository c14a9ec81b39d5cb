#!/usr/bin/env bash
# The cluster rows of scripts/bench.sh (issue 19; docs/scaling.md): 1, 2 and 3 nodes on one private
# PostgreSQL behind HAProxy (scripts/cluster.sh), the knowledge base on, on this machine's cores
# shared by the nodes, PostgreSQL, HAProxy and the load client. Prints "| area | what | result |
# target |" rows.
#   throughput: wikaf_cluster_client at speed through HAProxy's plain loopback listener (HTTP
#     batches and WebSocket sessions, half each); PostgreSQL's commits per second over the same
#     window; CPU per epoch on each side as epochs per node CPU-second and per PostgreSQL
#     CPU-second (on shared cores the nodes share the CPU: not a speed-up).
#   idle phones: tests/cluster/idle_phones.py, WIKAF_BENCH_IDLE_PHONES (5000) keep-alive connections
#     through HAProxy, one request each every 20 s, for WIKAF_BENCH_IDLE_S (60) s: connections held,
#     the nodes' connections meanwhile, HAProxy's memory, the latency of a request on an idle one.
#   fault-free: 3 nodes, 300 sessions at 1 Hz for FAULT_FREE_S seconds: sessions taken over from
#     another node and commits refused by a fence, summed over the nodes (no false takeovers).
#   failover: wikaf_bench_failover, sessions of one node with a long history streaming at 1 Hz when
#     that node is SIGKILLed, then (a fresh cluster) SIGSTOPped.
# Usage: scripts/bench_cluster.sh BUILD_DIR SECONDS FAILOVER_SESSIONS FAILOVER_EPOCHS [FAULT_FREE_S]
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build=$1 seconds=$2 failover_sessions=$3 failover_epochs=$4 fault_free_s=${5:-600}
idle_connections=${WIKAF_BENCH_IDLE_PHONES:-5000} idle_s=${WIKAF_BENCH_IDLE_S:-60}
work=$(mktemp -d "${TMPDIR:-/tmp}/wikaf-bench-cluster-XXXXXX")
chmod 0711 "$work"
cluster_pid=
stop_cluster() {
  if [ -n "$cluster_pid" ]; then
    kill "$cluster_pid" 2>/dev/null || true
    wait "$cluster_pid" 2>/dev/null || true
  fi
  cluster_pid=
}
trap 'stop_cluster; rm -rf "$work"' EXIT
export WIKAF_RATE_PER_S=1000000 WIKAF_RATE_BURST=1000000 WIKAF_LOG_LEVEL=warn
lease_s=${WIKAF_LEASE_S:-10}  # the nodes' lease_s (their default unless set)

start_cluster() {  # NODES DIR
  bash "$here/scripts/cluster.sh" --nodes "$1" --dir "$2" --build-dir "$build" --plain-http >"$2.out" 2>&1 &
  cluster_pid=$!
  for _ in $(seq 1 1200); do
    [ -f "$2/cluster.env" ] && break
    kill -0 "$cluster_pid" 2>/dev/null || { cat "$2.out" >&2; return 1; }
    sleep 0.1
  done
  [ -f "$2/cluster.env" ] || return 1
  # shellcheck disable=SC1091
  source "$2/cluster.env"
}

# CPU seconds a process and its reaped children used (utime, stime, cutime, cstime).
cpu_s() {
  awk -v hz="$(getconf CLK_TCK)" '{ print ($14 + $15 + $16 + $17) / hz }' "/proc/$1/stat" 2>/dev/null || echo 0
}
# PostgreSQL's CPU: the postmaster (its reaped backends included) and its live backends.
pg_cpu_s() {
  local postmaster total child
  postmaster=$(head -n 1 "$1/pg/data/postmaster.pid")
  total=$(cpu_s "$postmaster")
  for child in $(pgrep -P "$postmaster"); do total=$(awk -v a="$total" -v b="$(cpu_s "$child")" 'BEGIN { print a + b }'); done
  echo "$total"
}
pg_commits() {
  psql -qAtX "$WIKAF_CLUSTER_DB" -c "SELECT xact_commit FROM pg_stat_database WHERE datname = current_database()"
}

for nodes in 1 2 3; do
  dir=$work/c$nodes
  if ! start_cluster "$nodes" "$dir"; then
    echo "| cluster | $nodes nodes | did not start | - |"
    stop_cluster
    continue
  fi
  node_cpu0=0
  for k in $(seq 1 "$nodes"); do
    pid_var="WIKAF_CLUSTER_NODE${k}_PID"
    node_cpu0=$(awk -v a="$node_cpu0" -v b="$(cpu_s "${!pid_var}")" 'BEGIN { print a + b }')
  done
  pg_cpu0=$(pg_cpu_s "$dir") commits0=$(pg_commits)
  mkdir -p "$dir/run"
  out=$("$build/tests/cluster/wikaf_cluster_client" stream --url "$WIKAF_CLUSTER_HTTP_URL" \
    --admin-key "$WIKAF_CLUSTER_ADMIN_KEY" --out "$dir/run" --sessions 64 --seconds "$seconds" --rate-hz 0 \
    --batch 100 2>>"$dir/client.err" || true)
  commits1=$(pg_commits) pg_cpu1=$(pg_cpu_s "$dir")
  node_cpu1=0
  for k in $(seq 1 "$nodes"); do
    pid_var="WIKAF_CLUSTER_NODE${k}_PID"
    node_cpu1=$(awk -v a="$node_cpu1" -v b="$(cpu_s "${!pid_var}")" 'BEGIN { print a + b }')
  done
  line=$(grep -m1 '^cluster stream:' <<<"$out" || true)
  acked=$(sed -nE 's/.* ([0-9]+) epochs acknowledged in ([0-9.]+) s .*/\1/p' <<<"$line")
  elapsed=$(sed -nE 's/.* epochs acknowledged in ([0-9.]+) s .*/\1/p' <<<"$line")
  if [ -z "$acked" ] || [ -z "$elapsed" ]; then
    echo "| cluster | $nodes node(s) through HAProxy | no result (see $dir/client.err) | - |"
  else
    awk -v n="$nodes" -v a="$acked" -v e="$elapsed" -v c0="$commits0" -v c1="$commits1" \
      -v nc="$(awk -v x="$node_cpu0" -v y="$node_cpu1" 'BEGIN { print y - x }')" \
      -v pc="$(awk -v x="$pg_cpu0" -v y="$pg_cpu1" 'BEGIN { print y - x }')" 'BEGIN {
        printf "| cluster | %d node(s) through HAProxy, 64 sessions at speed (HTTP batches of 100, WebSocket), knowledge base | %.0f epochs/s acknowledged | - |\n", n, a / e
        printf "| cluster | %d node(s): PostgreSQL commits | %.0f /s | - |\n", n, (c1 - c0) / e
        printf "| cluster | %d node(s): epochs per node CPU-second / per PostgreSQL CPU-second | %.0f / %.0f | - |\n", n, (nc > 0 ? a / nc : 0), (pc > 0 ? a / pc : 0)
      }'
  fi
  stop_cluster
done

# Idle phones: keep-alive connections through HAProxy that send a request now and then; HAProxy
# holds them, the nodes hold only the connections of requests in flight and a few idle ones.
dir=$work/idle
if start_cluster 3 "$dir"; then
  metrics=
  for k in 1 2 3; do
    metrics_var="WIKAF_CLUSTER_NODE${k}_METRICS_URL"
    metrics="$metrics${metrics:+,}${!metrics_var}"
  done
  python3 "$here/tests/cluster/idle_phones.py" --url "$WIKAF_CLUSTER_HTTP_URL" --metrics "$metrics" \
    --haproxy-pid "$WIKAF_CLUSTER_HAPROXY_PID" --connections "$idle_connections" --seconds "$idle_s" \
    2>>"$dir.err" || echo "| cluster | idle phones | no result (see $dir.err) | - |"
else
  echo "| cluster | idle phones | the cluster did not start | - |"
fi
stop_cluster

# Fault-free: no session may move.
dir=$work/ff
if start_cluster 3 "$dir"; then
  mkdir -p "$dir/run"
  out=$("$build/tests/cluster/wikaf_cluster_client" stream --url "$WIKAF_CLUSTER_HTTP_URL" \
    --admin-key "$WIKAF_CLUSTER_ADMIN_KEY" --out "$dir/run" --sessions 300 --seconds "$fault_free_s" --rate-hz 1 \
    --batch 5 2>>"$dir/client.err" || true)
  moved=0 refused=0
  for k in 1 2 3; do
    metrics_var="WIKAF_CLUSTER_NODE${k}_METRICS_URL"
    metrics=$(curl -sf "${!metrics_var}" || true)
    moved=$((moved + $(awk '$1 == "wikaf_sessions_taken_over_total" { print int($2) }' <<<"$metrics")))
    refused=$((refused + $(awk '$1 == "wikaf_fence_refusals_total" { print int($2) }' <<<"$metrics")))
  done
  acked=$(sed -nE 's/.* ([0-9]+) epochs acknowledged in .*, retries ([0-9]+), errors ([0-9]+).*/\1 acknowledged, \2 retries, \3 errors/p' <<<"$out")
  echo "| cluster | fault-free ${fault_free_s} s, 3 nodes (lease ${lease_s} s), 300 sessions at 1 Hz: sessions taken over / fence refusals (${acked:-no result}) | $moved / $refused | 0 / 0 |"
else
  echo "| cluster | fault-free run | the cluster did not start | 0 / 0 |"
fi
stop_cluster

for signal in KILL STOP; do
  dir=$work/f$signal
  if ! start_cluster 3 "$dir"; then
    echo "| cluster | failover (SIG$signal) | the cluster did not start | - |"
    stop_cluster
    continue
  fi
  "$build/tests/bench/wikaf_bench_failover" --url "$WIKAF_CLUSTER_HTTP_URL" --admin-key "$WIKAF_CLUSTER_ADMIN_KEY" \
    --victim node2 --victim-pid "$WIKAF_CLUSTER_NODE2_PID" --sessions "$failover_sessions" \
    --epochs "$failover_epochs" --signal "$signal" 2>>"$dir.err" |
    sed -E "s/\| ([^|]*) \|\$/| \1 | $([ "$signal" = KILL ] && echo 'p99 <= 2 s' || echo "p99 <= lease ($lease_s s) + 2 s") |/" || true
  if [ "$signal" = KILL ]; then
    # The write volume's basis: PostgreSQL's bytes per stored epoch after the fill (heap with its
    # TOAST, indexes), and the checkpoints' bytes per session.
    psql -qAtX -F ' ' "$WIKAF_CLUSTER_DB" -c "VACUUM ANALYZE epochs" -c "SELECT count(*),
        pg_table_size('epochs'), pg_indexes_size('epochs'),
        (SELECT count(*) FROM checkpoints), pg_total_relation_size('checkpoints') FROM epochs" 2>>"$dir.err" |
      awk '$1 > 0 { printf "| cluster | PostgreSQL bytes per stored epoch (%d epochs): table with TOAST / indexes / in all | %.0f / %.0f / %.0f B |  - |\n", $1, $2 / $1, $3 / $1, ($2 + $3) / $1
                    if ($4 > 0) printf "| cluster | PostgreSQL checkpoint bytes per session (%d checkpoints) | %.0f B | - |\n", $4, $5 / $4 }' || true
  fi
  stop_cluster
done
