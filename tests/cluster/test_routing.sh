#!/usr/bin/env bash
# cluster.routing: scripts/cluster.sh starts PostgreSQL, 3 nodes and HAProxy (deploy/haproxy.cfg) as
# a user does; then, through HAProxy:
#   - requests without a session id are spread over the nodes (round robin);
#   - the same session id always reaches the same node, REST and the WebSocket upgrade alike, and
#     the sessions spread over all three;
#   - a node sees the client's address from the PROXY v2 header (in its log of a refused key);
#   - TLS ends at HAProxy (HTTPS with the cluster's certificate; a node answers behind it);
#   - a node killed with SIGKILL is marked down within 3 s and its sessions reach another node,
#     while the other sessions stay where they were; brought back, it gets its sessions again;
#   - SIGTERM to scripts/cluster.sh leaves no process behind.
# Usage: test_routing.sh SOURCE_DIR BUILD_DIR
set -euo pipefail
src=$1 build=$2
dir=$(mktemp -d "${TMPDIR:-/tmp}/wikaf-cluster-routing-XXXXXX")
chmod 0711 "$dir"  # the PostgreSQL user (wikaf-pg when run by root) reaches its directory below
cluster_pid=
cleanup() {
  if [ -n "$cluster_pid" ] && kill -0 "$cluster_pid" 2>/dev/null; then
    kill "$cluster_pid" 2>/dev/null || true
    wait "$cluster_pid" 2>/dev/null || true
  fi
  rm -rf "$dir"
}
trap cleanup EXIT
fail() {
  echo "FAIL: $*" >&2
  for f in "$dir"/cluster/node*.log "$dir"/cluster/haproxy.log; do
    [ -f "$f" ] && { echo "--- $f" >&2; tail -n 15 "$f" >&2; }
  done
  exit 1
}

WIKAF_LOG_LEVEL=info bash "$src/scripts/cluster.sh" --nodes 3 --dir "$dir/cluster" --build-dir "$build" \
  --plain-http >"$dir/cluster.out" 2>&1 &
cluster_pid=$!
for _ in $(seq 1 900); do
  [ -f "$dir/cluster/cluster.env" ] && break
  kill -0 "$cluster_pid" 2>/dev/null || { cat "$dir/cluster.out" >&2; fail "scripts/cluster.sh ended"; }
  sleep 0.1
done
[ -f "$dir/cluster/cluster.env" ] || fail "the cluster did not come up within 90 s"
# shellcheck disable=SC1091
source "$dir/cluster/cluster.env"
grep -q "admin key: $WIKAF_CLUSTER_ADMIN_KEY" "$dir/cluster.out" || fail "the admin key is not printed"
grep -q "https://127.0.0.1:" "$dir/cluster.out" || fail "the HTTPS URL is not printed"
base=$WIKAF_CLUSTER_HTTP_URL
admin=$WIKAF_CLUSTER_ADMIN_KEY

probe() { python3 "$src/tests/cluster/routing_probe.py" "$@"; }
# The node that answered (its Wikaf-Node header), the rest of the arguments going to curl.
node_of() {
  curl -s -o /dev/null -D - --max-time 10 "$@" | tr -d '\r' | sed -n 's/^[Ww]ikaf-[Nn]ode: //p' | head -n 1
}

key=$(curl -fsS --max-time 10 -H "Authorization: Bearer $admin" -H "Content-Type: application/json" \
  -d '{"role":"device","user":"routing"}' "$base/v1/keys" | sed -n 's/.*"key":"\([^"]*\)".*/\1/p')
[ -n "$key" ] || fail "no device key"

# 30 sessions, opened through HAProxy: the opening requests are spread.
probe open "$base" "$key" 30 >"$dir/opened" || fail "cannot open the sessions"
mapfile -t ids < <(cut -d' ' -f1 "$dir/opened")
[ "$(cut -d' ' -f2 "$dir/opened" | sort -u | grep -vc '^-$')" -ge 2 ] ||
  fail "POST /v1/sessions always reached one node: $(cut -d' ' -f2 "$dir/opened" | sort -u | tr '\n' ' ')"

# Each session's node: three times over REST (two routes) and once over the WebSocket, all the same.
declare -A home per_node
probe nodes "$base" "$key" "${ids[@]}" >"$dir/before"
while read -r id a b c w; do
  [ "$a" != - ] || fail "no Wikaf-Node for $id"
  [ "$a" = "$b" ] && [ "$a" = "$c" ] || fail "the REST requests of $id reached several nodes: $a $b $c"
  [ "$w" = "$a" ] || fail "the WebSocket of $id reached $w, its REST requests $a"
  home[$id]=$a
  per_node[$a]=$((${per_node[$a]:-0} + 1))
done <"$dir/before"
[ "${#home[@]}" = 30 ] || fail "probed ${#home[@]} sessions, not 30"
[ "${#per_node[@]}" = 3 ] || fail "the 30 sessions hash to ${#per_node[@]} nodes, not 3: ${!per_node[*]}"
echo "sessions per node: $(for n in "${!per_node[@]}"; do printf '%s=%s ' "$n" "${per_node[$n]}"; done)"

# PROXY v2: a refused key sent from 127.0.0.2 is logged by the node with that address.
curl -s -o /dev/null --max-time 10 --interface 127.0.0.2 -H "Authorization: Bearer wk_not_a_key_at_all_0000" \
  "$base/v1/sessions" || true
seen=0
for _ in $(seq 1 50); do
  grep -h '"remote":"127.0.0.2"' "$dir"/cluster/node*.log >/dev/null 2>&1 && { seen=1; break; }
  sleep 0.1
done
[ "$seen" = 1 ] || fail "no node logged the client's address 127.0.0.2"

# TLS at HAProxy: HTTPS with the cluster's certificate reaches a node.
[ -n "$(node_of --cacert "$WIKAF_CLUSTER_CA" "$WIKAF_CLUSTER_URL/readyz")" ] || fail "HTTPS through HAProxy failed"
curl -s -o /dev/null --max-time 5 "${WIKAF_CLUSTER_URL/https:/http:}/readyz" && fail "plain HTTP on the TLS port answered"

# SIGKILL the node with the most sessions: marked down, its sessions move, the others stay.
victim=$(for n in "${!per_node[@]}"; do echo "${per_node[$n]} $n"; done | sort -rn | head -n 1 | cut -d' ' -f2)
victim_pid_var=WIKAF_CLUSTER_NODE${victim#node}_PID
detect_s=$(probe kill "$WIKAF_CLUSTER_STATS_SOCKET" "$victim" "${!victim_pid_var}") ||
  fail "$victim is not marked down within 10 s of SIGKILL"
echo "$victim marked down ${detect_s} s after SIGKILL"
python3 -c "import sys; sys.exit(0 if float(sys.argv[1]) <= 3.0 else 1)" "$detect_s" ||
  fail "$victim was marked down only after $detect_s s (limit 3 s)"
probe nodes "$base" "$key" "${ids[@]}" >"$dir/moved"
while read -r id a b c w; do
  if [ "${home[$id]}" = "$victim" ]; then
    [ "$a" != - ] && [ "$a" != "$victim" ] || fail "$id of the killed $victim answered by '$a'"
    [ "$a" = "$b" ] && [ "$a" = "$c" ] && [ "$a" = "$w" ] || fail "moved $id reached several nodes: $a $b $c $w"
  else
    [ "$a" = "${home[$id]}" ] && [ "$w" = "$a" ] || fail "$id of ${home[$id]} moved to $a/$w although only $victim died"
  fi
done <"$dir/moved"

# Back: SIGUSR1 makes scripts/cluster.sh start the dead node again; its sessions return to it.
kill -USR1 "$cluster_pid"
up=0
for _ in $(seq 1 300); do
  bash "$src/scripts/cluster.sh" status "$dir/cluster" 2>/dev/null | grep -q "^$victim UP$" && { up=1; break; }
  sleep 0.2
done
[ "$up" = 1 ] || fail "$victim did not come back up within 60 s"
probe nodes "$base" "$key" "${ids[@]}" >"$dir/back"
while read -r id a b c w; do
  [ "$a" = "${home[$id]}" ] && [ "$w" = "$a" ] || fail "$id did not return to ${home[$id]} (reached $a, $w)"
done <"$dir/back"
echo "$victim back: its ${per_node[$victim]} sessions reach it again"

# Stop: nothing left behind (nodes, HAProxy, PostgreSQL and the watchers).
source "$dir/cluster/cluster.env"
pids="$WIKAF_CLUSTER_HAPROXY_PID"
for k in 1 2 3; do v=WIKAF_CLUSTER_NODE${k}_PID; pids="$pids ${!v}"; done
postmaster=$(head -n 1 "$dir/cluster/pg/data/postmaster.pid")
kill -TERM "$cluster_pid"
wait "$cluster_pid" || fail "scripts/cluster.sh did not end cleanly on SIGTERM"
cluster_pid=
# Gone: no such process, or only a zombie left for its new parent to reap (the postmaster is
# detached by pg_ctl; the machine's init may reap late). Up to 10 s on a loaded machine.
gone() { ! kill -0 "$1" 2>/dev/null || [ "$(awk '{ print $3 }' "/proc/$1/stat" 2>/dev/null)" = Z ]; }
for pid in $pids $postmaster; do
  for _ in $(seq 1 100); do
    gone "$pid" && break
    sleep 0.1
  done
  gone "$pid" || fail "process $pid ($(tr '\0' ' ' <"/proc/$pid/cmdline" 2>/dev/null)) outlived scripts/cluster.sh"
done
# PostgreSQL's own watcher (scripts/pg_local.sh --owner-pid) notices its owner's end within 1 s
# and then stops the server: up to 10 s here too.
for _ in $(seq 1 100); do
  pgrep -f -- "$dir/cluster" >/dev/null || break
  sleep 0.1
done
if pgrep -f -- "$dir/cluster" >/dev/null; then
  pgrep -af -- "$dir/cluster" >&2
  fail "processes naming the cluster's directory outlived it"
fi
echo ok
