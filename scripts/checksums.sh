#!/usr/bin/env bash
# The project's measured outputs, as one SHA-256 a line: a refactor keeps every line identical.
# Usage: scripts/checksums.sh [BUILD_DIR] > checksums.txt   (default build/; it must be built)
#   vienna-*        `wikaf eval` on seeds 1..20 (both models), the knowledge base and pass-through
#   ipin-*          `wikaf eval LOG...` on the six IPIN dev walks: every estimates, smoothed and
#                   trace CSV, and the printed scores, for both prefilters
#   simulate-*      `wikaf simulate --seed 3`, its epochs and truth, and the engine's explained estimates
#   fingerprints    `wikaf_dump_fingerprints rules/` (every epoch's verdicts, sigmas, flags, reasons)
#   api-http/ws-*   `wikaf serve` on 127.0.0.1 (port 0, temporary database) and `wikaf replay` of
#                   the six walks over HTTP batches and over the WebSocket: every estimates CSV
# Everything runs on this machine's loopback and stops by itself.
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build=${1:-$here/build}
build=$(cd "$build" && pwd)
wikaf=$build/server/wikaf
dump=$(find "$build" -name wikaf_dump_fingerprints -type f -perm -u+x | head -1)
[ -x "$wikaf" ] || { echo "checksums: no wikaf binary under $build" >&2; exit 1; }
[ -x "$dump" ] || { echo "checksums: no wikaf_dump_fingerprints under $build" >&2; exit 1; }
logs=("$here"/../shared/data/ipin2023/dev/*.txt)
tmp=$(mktemp -d)
server_pid=
cleanup() {
  [ -n "$server_pid" ] && kill "$server_pid" 2>/dev/null && wait "$server_pid" 2>/dev/null
  rm -rf "$tmp"
}
trap cleanup EXIT
sum() { sha256sum | cut -d' ' -f1; }

# Relative output paths, so that the printed report path is the same in every run.
cd "$tmp"
for pf in clips pass-through; do
  echo "vienna-$pf $("$wikaf" eval --prefilter "$pf" 2>&1 | sum)"
  mkdir -p "ipin-$pf"
  echo "ipin-$pf-scores $("$wikaf" eval --prefilter "$pf" --out-dir "ipin-$pf" "${logs[@]}" 2>&1 | sum)"
  for f in "$tmp/ipin-$pf"/*.csv; do
    echo "ipin-$pf-$(basename "$f") $(sum < "$f")"
  done
done
echo "simulate-seed3 $("$wikaf" simulate --seed 3 2>&1 | sum)"
echo "simulate-estimate-seed3 $("$wikaf" simulate --seed 3 --estimate --explain 2>&1 | sum)"
echo "fingerprints $("$dump" "$here/rules" | sum)"

# The service's answers: a real server, a device key, both transports.
db="$tmp/wikaf.db"
"$wikaf" keys create --create --role admin --user checksums --db "$db" > "$tmp/admin.txt" 2>&1
key=$("$wikaf" keys create --role device --user walker --db "$db" | grep -o 'wk_[A-Za-z0-9_]*' | head -1)
"$wikaf" serve --listen 127.0.0.1:0 --db "$db" --rate-per-s 100000 --rate-burst 100000 > "$tmp/serve.out" 2> "$tmp/serve.err" &
server_pid=$!
for _ in $(seq 100); do grep -q 'websocket on' "$tmp/serve.out" 2>/dev/null && break; sleep 0.1; done
url=$(grep -o 'http://[0-9.:]*' "$tmp/serve.out" | head -1)
ws=$(grep -o 'ws://[0-9.:]*/v1/ws' "$tmp/serve.out" | head -1)
for transport in http ws; do
  mkdir -p "$tmp/api-$transport"
  WIKAF_KEY=$key "$wikaf" replay --url "$url" --ws-url "$ws" --transport "$transport" \
    --out-dir "$tmp/api-$transport" "${logs[@]}" > /dev/null 2>&1
  for f in "$tmp/api-$transport"/*.csv; do
    echo "api-$transport-$(basename "$f") $(sum < "$f")"
  done
done
