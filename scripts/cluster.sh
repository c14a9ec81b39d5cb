#!/usr/bin/env bash
# A local WiKaF cluster on 127.0.0.1: a private PostgreSQL (scripts/pg_local.sh), N `wikaf serve`
# nodes on it and HAProxy in front with deploy/haproxy.cfg (TLS with a self-signed certificate made
# here). Prints the URLs and the admin key, then runs until Ctrl-C or SIGTERM and stops everything
# it started (the nodes, HAProxy, PostgreSQL). See docs/scaling.md.
#
# Usage: scripts/cluster.sh [--nodes 3] [--dir DIR] [--build-dir DIR] [--plain-http]
#        scripts/cluster.sh status DIR    each node's state in HAProxy (UP, DOWN, ...), one a line
#   --nodes N       nodes node1..nodeN, 1..8 (default 3)
#   --dir DIR       where the database, certificate, logs and cluster.env go (default: a new
#                   temporary directory, removed at the end; a given DIR is kept)
#   --build-dir D   the build with server/wikaf (default: build/ next to scripts/)
#   --plain-http    also a plain-HTTP HAProxy listener on 127.0.0.1, for loopback tests (default: off)
#
# Once everything answers it writes DIR/cluster.env (mode 600; shell variables: the URLs, ports,
# admin key, database URL and process ids) and prints the same. SIGUSR1 starts again every node
# that is not running, on its former port (a test kills a node and brings it back this way).
# Nodes take every other setting from WIKAF_* variables in the environment (e.g. WIKAF_RATE_PER_S).
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)

usage() {
  sed -n '7,13p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//' >&2
  exit 2
}

# Each node's state as HAProxy's stats socket tells it: "nodeK STATE" lines.
haproxy_states() {
  python3 - "$1" <<'PY'
import socket, sys
s = socket.socket(socket.AF_UNIX)
s.settimeout(5)
s.connect(sys.argv[1])
s.sendall(b"show stat\n")
data = b""
while True:
    chunk = s.recv(65536)
    if not chunk:
        break
    data += chunk
for line in data.decode().splitlines():
    f = line.split(",")
    if len(f) > 17 and f[0] == "wikaf_nodes" and f[1].startswith("node"):
        print(f[1], f[17])
PY
}
if [ "${1:-}" = status ]; then
  [ $# -eq 2 ] || usage
  haproxy_states "$2/haproxy.sock"
  exit
fi

nodes=3 dir= build_dir=$here/build plain_http=0
while [ $# -gt 0 ]; do
  case "$1" in
    --nodes) [ $# -ge 2 ] || usage; nodes=$2; shift 2 ;;
    --dir) [ $# -ge 2 ] || usage; dir=$2; shift 2 ;;
    --build-dir) [ $# -ge 2 ] || usage; build_dir=$2; shift 2 ;;
    --plain-http) plain_http=1; shift ;;
    -h | --help) usage ;;
    *) echo "cluster: unknown argument $1" >&2; usage ;;
  esac
done
[[ $nodes =~ ^[1-8]$ ]] || { echo "cluster: --nodes must be 1..8 (deploy/haproxy.cfg lists 8)" >&2; exit 2; }
wikaf=$build_dir/server/wikaf
[ -x "$wikaf" ] || { echo "cluster: $wikaf is missing (build the target wikaf)" >&2; exit 1; }
command -v haproxy >/dev/null || { echo "cluster: haproxy is missing (scripts/setup.sh installs it)" >&2; exit 1; }
keep_dir=1
if [ -z "$dir" ]; then
  dir=$(mktemp -d "${TMPDIR:-/tmp}/wikaf-cluster-XXXXXX")
  keep_dir=0
fi
mkdir -p "$dir"
dir=$(cd "$dir" && pwd)
chmod 0711 "$dir"  # pg_local's wikaf-pg must reach its data directory below

free_port() {
  python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1]); s.close()'
}

declare -A node_pid node_port
haproxy_pid= watcher_pid= sleeper_pid=
stopping=0

stop_all() {
  [ "$stopping" = 0 ] || return 0
  stopping=1
  trap '' INT TERM USR1
  local k
  [ -n "$haproxy_pid" ] && kill "$haproxy_pid" 2>/dev/null || true
  for k in "${!node_pid[@]}"; do
    kill -CONT "${node_pid[$k]}" 2>/dev/null || true  # a stopped node cannot act on TERM
    kill "${node_pid[$k]}" 2>/dev/null || true
  done
  # 20 s for a clean stop, then SIGKILL.
  local pid _
  for pid in "${node_pid[@]}" $haproxy_pid; do
    for _ in $(seq 1 200); do
      kill -0 "$pid" 2>/dev/null || break
      sleep 0.1
    done
    kill -KILL "$pid" 2>/dev/null || true
    wait "$pid" 2>/dev/null || true
  done
  for pid in $watcher_pid $sleeper_pid; do kill "$pid" 2>/dev/null || true; done
  bash "$here/scripts/pg_local.sh" stop "$dir/pg" >/dev/null 2>&1 || true
  rm -f "$dir/cluster.env"
  [ "$keep_dir" = 1 ] || rm -rf "$dir"
}
trap 'stop_all; exit 0' INT TERM
trap 'stop_all' EXIT

# Waits until node k has started: its start-up line is out and its metrics listener answers (its
# log is DIR/nodeK.log); false if it ended first. HAProxy's /readyz checks decide when it is used.
wait_ready() {
  local k=$1 pid=${node_pid[$1]} _
  for _ in $(seq 1 600); do
    kill -0 "$pid" 2>/dev/null || return 1
    # The node expects a PROXY header from 127.0.0.1: its metrics port answers plainly instead.
    if curl -fsS -o /dev/null --max-time 2 "http://127.0.0.1:$(cat "$dir/node$k.metrics_port")/metrics" 2>/dev/null &&
       grep -q "listening on" "$dir/node$k.out" 2>/dev/null; then
      return 0
    fi
    sleep 0.1
  done
  return 1
}

start_node() {
  local k=$1
  [ -n "${node_port[$k]:-}" ] || node_port[$k]=$(free_port)
  [ -f "$dir/node$k.metrics_port" ] || free_port >"$dir/node$k.metrics_port"
  WIKAF_DB=$db_url WIKAF_ADMIN_KEY=$admin_key "$wikaf" serve --exit-with-parent --node-id "node$k" \
    --listen "127.0.0.1:${node_port[$k]}" --metrics-listen "127.0.0.1:$(cat "$dir/node$k.metrics_port")" \
    --proxy-protocol-from 127.0.0.1 >"$dir/node$k.out" 2>>"$dir/node$k.log" </dev/null &
  node_pid[$k]=$!
  wait_ready "$k" || { tail -n 20 "$dir/node$k.log" >&2; echo "cluster: node$k did not start" >&2; return 1; }
}

restart_dead_nodes() {
  [ "$stopping" = 0 ] || return 0
  local k
  for k in $(seq 1 "$nodes"); do
    if ! kill -0 "${node_pid[$k]}" 2>/dev/null; then
      wait "${node_pid[$k]}" 2>/dev/null || true
      echo "cluster: starting node$k again on port ${node_port[$k]}"
      start_node "$k" || true
    fi
  done
  write_env
}

write_env() {
  local k tmp=$dir/cluster.env.tmp
  (
    umask 077
    {
      echo "WIKAF_CLUSTER_URL=https://127.0.0.1:$https_port"
      [ "$plain_http" = 1 ] && echo "WIKAF_CLUSTER_HTTP_URL=http://127.0.0.1:$http_port"
      echo "WIKAF_CLUSTER_CA=$dir/haproxy.crt"
      echo "WIKAF_CLUSTER_ADMIN_KEY=$admin_key"
      echo "WIKAF_CLUSTER_DB=$db_url"
      echo "WIKAF_CLUSTER_NODES=$nodes"
      echo "WIKAF_CLUSTER_PID=$$"
      echo "WIKAF_CLUSTER_HAPROXY_PID=$haproxy_pid"
      echo "WIKAF_CLUSTER_STATS_SOCKET=$dir/haproxy.sock"
      for k in $(seq 1 "$nodes"); do
        echo "WIKAF_CLUSTER_NODE${k}_URL=http://127.0.0.1:${node_port[$k]}"
        echo "WIKAF_CLUSTER_NODE${k}_METRICS_URL=http://127.0.0.1:$(cat "$dir/node$k.metrics_port")/metrics"
        echo "WIKAF_CLUSTER_NODE${k}_PID=${node_pid[$k]}"
        echo "WIKAF_CLUSTER_NODE${k}_LOG=$dir/node$k.log"
      done
    } >"$tmp"
  )
  mv "$tmp" "$dir/cluster.env"
}

# PostgreSQL, stopped by its watcher too should this script be killed.
db_url=$(bash "$here/scripts/pg_local.sh" start "$dir/pg" --owner-pid $$)
admin_key="wk_cluster_admin_$(openssl rand -hex 16)"

# The certificate HAProxy presents (self-signed, for 127.0.0.1 and localhost).
(umask 077 && openssl req -x509 -newkey rsa:2048 -nodes -days 30 -subj /CN=localhost \
  -addext "subjectAltName=IP:127.0.0.1,DNS:localhost" -keyout "$dir/haproxy.key" -out "$dir/haproxy.crt" \
  >/dev/null 2>&1 && cat "$dir/haproxy.crt" "$dir/haproxy.key" >"$dir/haproxy.pem")

# Node 1 first: it applies the migrations and registers the admin key; then the others.
for k in $(seq 1 "$nodes"); do start_node "$k"; done

https_port=$(free_port)
http_port=$(free_port)
haproxy_env=(WIKAF_HAPROXY_HTTPS="127.0.0.1:$https_port" WIKAF_HAPROXY_CERT="$dir/haproxy.pem"
  WIKAF_HAPROXY_STATS_SOCKET="$dir/haproxy.sock")
[ "$plain_http" = 1 ] && haproxy_env+=(WIKAF_HAPROXY_HTTP="127.0.0.1:$http_port")
# HAProxy's connection limit within the descriptors this machine allows (two per connection).
fd_limit=$(ulimit -Hn)
[ "$fd_limit" = unlimited ] && fd_limit=1048576
haproxy_env+=(WIKAF_HAPROXY_MAXCONN=$(( (fd_limit - 1000) / 2 < 50000 ? (fd_limit - 1000) / 2 : 50000 )))
[ "$(id -u)" -eq 0 ] && id -u haproxy >/dev/null 2>&1 && haproxy_env+=(WIKAF_HAPROXY_USER=haproxy)
for k in $(seq 1 "$nodes"); do haproxy_env+=("WIKAF_NODE$k=127.0.0.1:${node_port[$k]}"); done
env "${haproxy_env[@]}" haproxy -db -f "$here/deploy/haproxy.cfg" >"$dir/haproxy.log" 2>&1 </dev/null &
haproxy_pid=$!
# HAProxy does not end with this script by itself: a watcher stops it should this script be killed.
setsid bash -c 'while kill -0 "$1" 2>/dev/null; do sleep 1; done; kill "$2" 2>/dev/null' _ $$ "$haproxy_pid" \
  </dev/null >/dev/null 2>&1 &
watcher_pid=$!
# Ready when HAProxy has checked every node up.
for attempt in $(seq 1 300); do
  kill -0 "$haproxy_pid" 2>/dev/null || { cat "$dir/haproxy.log" >&2; echo "cluster: haproxy ended" >&2; exit 1; }
  [ -S "$dir/haproxy.sock" ] && [ "$(haproxy_states "$dir/haproxy.sock" 2>/dev/null | grep -c ' UP$')" = "$nodes" ] && break
  [ "$attempt" = 300 ] && { echo "cluster: HAProxy does not see every node up" >&2; exit 1; }
  sleep 0.1
done

echo "cluster: $nodes nodes on PostgreSQL behind HAProxy (directory $dir)"
echo "  HTTPS (HAProxy):  https://127.0.0.1:$https_port  (self-signed: --cacert $dir/haproxy.crt)"
[ "$plain_http" = 1 ] && echo "  HTTP (HAProxy, loopback tests): http://127.0.0.1:$http_port"
for k in $(seq 1 "$nodes"); do
  echo "  node$k: http://127.0.0.1:${node_port[$k]} (expects HAProxy's PROXY header), metrics" \
    "http://127.0.0.1:$(cat "$dir/node$k.metrics_port")/metrics, log $dir/node$k.log"
done
echo "  PostgreSQL: $db_url"
echo "  admin key: $admin_key"
echo "cluster: Ctrl-C stops everything; kill -USR1 $$ starts dead nodes again"
write_env  # last: a harness waiting for it finds everything above printed

trap 'restart_dead_nodes' USR1
while :; do
  sleep 1 &
  sleeper_pid=$!
  wait "$sleeper_pid" 2>/dev/null || true
done
