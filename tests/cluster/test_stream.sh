#!/usr/bin/env bash
# cluster.fault_free, cluster.failover, cluster.one_node: scripts/cluster.sh (PostgreSQL, NODES
# nodes, HAProxy), 300 sessions streamed through HAProxy for about 60 s by wikaf_cluster_client (half
# HTTP batches, half WebSocket, 1 epoch/s each), then its checker against a fresh single node (SQLite).
#   fault_free: nothing else happens (every node must have answered).
#   failover:   node2 is SIGKILLed 20 s in and started again 20 s later; node3 is SIGSTOPped 30 s in
#               for longer than a lease (lease_s + 5 s; the test runs the nodes with a 5 s lease)
#               and then SIGCONTed.
# Usage: test_stream.sh fault_free|failover NODES SOURCE_DIR CLUSTER_CLIENT
set -euo pipefail
scenario=$1 nodes=$2 src=$3 client=$4
build=$(cd "$(dirname "$client")/../.." && pwd)  # tests/cluster/wikaf_cluster_client in the build tree
dir=$(mktemp -d "${TMPDIR:-/tmp}/wikaf-cluster-$scenario-XXXXXX")
chmod 0711 "$dir"  # the PostgreSQL user (wikaf-pg when run by root) reaches its directory below
cluster_pid= single_pid=
cleanup() {
  for pid in $single_pid $cluster_pid; do
    kill "$pid" 2>/dev/null || true
    wait "$pid" 2>/dev/null || true
  done
  rm -rf "$dir"
}
trap cleanup EXIT
fail() {
  echo "FAIL: $*" >&2
  for f in "$dir"/cluster/node*.log "$dir"/cluster/haproxy.log "$dir/single.log"; do
    [ -f "$f" ] && { echo "--- $f" >&2; tail -n 15 "$f" >&2; }
  done
  exit 1
}
ulimit -n "$(ulimit -Hn)" 2>/dev/null || true

# The load comes from one address: lift the per-key rate (a node's bucket) for the run.
export WIKAF_RATE_PER_S=100000 WIKAF_RATE_BURST=100000 WIKAF_LOG_LEVEL=warn
# A short lease, so that the paused node's sessions move within the test's minute.
export WIKAF_LEASE_S=${WIKAF_LEASE_S:-5}
bash "$src/scripts/cluster.sh" --nodes "$nodes" --dir "$dir/cluster" --build-dir "$build" --plain-http \
  >"$dir/cluster.out" 2>&1 &
cluster_pid=$!
for _ in $(seq 1 900); do
  [ -f "$dir/cluster/cluster.env" ] && break
  kill -0 "$cluster_pid" 2>/dev/null || { cat "$dir/cluster.out" >&2; fail "scripts/cluster.sh ended"; }
  sleep 0.1
done
[ -f "$dir/cluster/cluster.env" ] || fail "the cluster did not come up within 90 s"
# shellcheck disable=SC1091
source "$dir/cluster/cluster.env"

# The single node the cluster's answers are compared with: SQLite, its own admin key.
single_key="wk_single_admin_$(openssl rand -hex 16)"
WIKAF_ADMIN_KEY=$single_key "$build/server/wikaf" serve --exit-with-parent --listen 127.0.0.1:0 \
  --db "$dir/single.db" >"$dir/single.out" 2>"$dir/single.log" </dev/null &
single_pid=$!
for _ in $(seq 1 300); do
  grep -q "listening on" "$dir/single.out" 2>/dev/null && break
  kill -0 "$single_pid" 2>/dev/null || fail "the single node ended"
  sleep 0.1
done
single_url=$(grep -oE "http://127.0.0.1:[0-9]+" "$dir/single.out" | head -n 1)
[ -n "$single_url" ] || fail "the single node did not start"

mkdir -p "$dir/run"
"$client" stream --url "$WIKAF_CLUSTER_HTTP_URL" --admin-key "$WIKAF_CLUSTER_ADMIN_KEY" --out "$dir/run" \
  --sessions 300 --seconds 60 --rate-hz 1 --batch 5 --min-acked 30 &
client_pid=$!
if [ "$scenario" = failover ]; then
  lease_s=$WIKAF_LEASE_S
  sleep 20
  echo "failover: SIGKILL node2"
  kill -KILL "$WIKAF_CLUSTER_NODE2_PID"
  sleep 10
  echo "failover: SIGSTOP node3 for $((lease_s + 5)) s"
  kill -STOP "$WIKAF_CLUSTER_NODE3_PID"
  sleep 10
  echo "failover: node2 started again"
  kill -USR1 "$cluster_pid"
  sleep $((lease_s + 5 - 10))
  kill -CONT "$WIKAF_CLUSTER_NODE3_PID"
  echo "failover: SIGCONT node3"
fi
wait "$client_pid" || fail "the stream failed"
# After the failover, the killed and the paused node's sessions continued elsewhere, and some went
# back to their node once it was up again (node2 started again 20 s after the kill, node3 continued
# 20 s before the end; the sessions move back after handback_delay_s, 3 s).
moved=0
returned=0
[ "$scenario" = failover ] && moved=10 && returned=5
"$client" check --url "$WIKAF_CLUSTER_HTTP_URL" --admin-key "$WIKAF_CLUSTER_ADMIN_KEY" --out "$dir/run" \
  --single-url "$single_url" --single-admin-key "$single_key" --min-moved "$moved" \
  --min-returned "$returned" || fail "the checker found violations"
if [ "$scenario" = fault_free ]; then
  # Every node answered: the sessions were spread (a node that answers nothing fails this). No
  # session was taken over from another node, and no commit was refused by a fence: without a
  # fault a session stays on the node the hash chose.
  for k in $(seq 1 "$nodes"); do
    grep -q "	node$k	" "$dir/run/acks.tsv" || fail "node$k acknowledged nothing"
    metrics_var="WIKAF_CLUSTER_NODE${k}_METRICS_URL"
    metrics=$(curl -sf "${!metrics_var}") || fail "node$k's metrics"
    for counter in wikaf_sessions_taken_over_total wikaf_fence_refusals_total; do
      value=$(awk -v c="$counter" '$1 == c { print $2 }' <<<"$metrics")
      [ "$value" = 0 ] || fail "node$k: $counter is ${value:-missing} in a fault-free run"
    done
  done
fi
if [ "$scenario" = failover ]; then
  # The counters of the moves: sessions taken over from another node, and commits a fence refused
  # (the paused node's late ones, when a request was in flight as it stopped).
  taken=0
  for k in $(seq 1 "$nodes"); do
    metrics_var="WIKAF_CLUSTER_NODE${k}_METRICS_URL"
    metrics=$(curl -sf "${!metrics_var}") || fail "node$k's metrics"
    echo "node$k: $(grep -E '^wikaf_(sessions_taken_over|fence_refusals|sessions_given_up)_total' <<<"$metrics" | tr '\n' ' ')"
    taken=$((taken + $(awk '$1 == "wikaf_sessions_taken_over_total" { print int($2) }' <<<"$metrics")))
  done
  [ "$taken" -gt 0 ] || fail "no session was taken over from another node"
fi
echo ok
