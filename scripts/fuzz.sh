#!/usr/bin/env bash
# Fuzzing: builds the fuzz targets with clang, libFuzzer, AddressSanitizer and UBSan (build-fuzz/)
# and runs each for SECONDS (default 60) on a copy of its seed corpus. Prints executions and any
# crash (the reproducer is left in build-fuzz/crashes/). Usage: scripts/fuzz.sh [SECONDS] [TARGET...];
# scripts/fuzz.sh --build [TARGET...] builds them and runs none (scripts/test.sh, beside the tests).
# Environment: WIKAF_FUZZ_BUILD_DIR (default build-fuzz), WIKAF_FUZZ_SKIP_SETUP=1 (the project's
# dependencies are known to be installed, as in scripts/test.sh: scripts/setup.sh is not run again),
# WIKAF_FUZZ_OWNER_PID (with --build, run as a process group's leader: the build stops when that
# process is gone).
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bdir=${WIKAF_FUZZ_BUILD_DIR:-$here/build-fuzz}
build_only=0
seconds=60
if [ "${1:-}" = --build ]; then
  build_only=1
  shift
elif [ $# -gt 0 ]; then
  seconds=$1
  shift
fi
if ! [[ "$seconds" =~ ^[1-9][0-9]*$ ]]; then
  echo "fuzz: SECONDS must be a whole number of seconds, not '$seconds' (usage: scripts/fuzz.sh [SECONDS] [TARGET...])" >&2
  exit 2
fi
targets=("$@")
if [ $build_only = 1 ] && [ -n "${WIKAF_FUZZ_OWNER_PID:-}" ]; then
  # Stops this group (the build with it) once the owner is gone, say killed without its traps.
  (
    while kill -0 "$WIKAF_FUZZ_OWNER_PID" 2>/dev/null; do sleep 2; done
    kill -- -$$ 2>/dev/null
  ) &
  owner_watch=$!
  trap 'kill "$owner_watch" 2>/dev/null || true' EXIT
fi
all_targets=(epoch_json scenario_json getsensordata calibration_json query_params rule_upload session_state)
[ ${#targets[@]} -gt 0 ] || targets=("${all_targets[@]}")
for t in "${targets[@]}"; do
  [[ " ${all_targets[*]} " == *" $t "* ]] || { echo "fuzz: no fuzz target '$t' (targets: ${all_targets[*]})" >&2; exit 2; }
done
if ! command -v clang++ >/dev/null || ! dpkg-query -W -f='${Status}' libclang-rt-14-dev 2>/dev/null | grep -q "install ok"; then
  [ "$(id -u)" -eq 0 ] || { echo "fuzz: need root to install clang" >&2; exit 1; }
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends clang libclang-rt-14-dev >/dev/null
fi
[ "${WIKAF_FUZZ_SKIP_SETUP:-0}" = 1 ] || "$here/scripts/setup.sh" >/dev/null  # the project's own dependencies
cmake -S "$here" -B "$bdir" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_C_COMPILER=clang \
  -DCMAKE_CXX_COMPILER=clang++ -DWIKAF_FUZZ=ON -DWIKAF_WITH_CLIPS=OFF \
  -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -gline-tables-only" >/dev/null  # quicker to build; stacks keep lines
mkdir -p "$bdir/crashes"
# All targets in one build, so that both cores stay busy until the last object.
cmake --build "$bdir" -j"$(nproc)" --target "${targets[@]/#/fuzz_}" >/dev/null
[ $build_only = 0 ] || exit 0
status=0
for t in "${targets[@]}"; do
  corpus="$bdir/corpus/$t"
  mkdir -p "$corpus"
  cp -n "$here/tests/fuzz/corpus/$t/"* "$corpus/" 2>/dev/null || true
  log="$bdir/fuzz_$t.log"
  if "$bdir/tests/fuzz/fuzz_$t" -max_total_time="$seconds" -max_len=65536 -rss_limit_mb=2048 \
       -artifact_prefix="$bdir/crashes/${t}-" "$corpus" >"$log" 2>&1; then
    result="no crash"
  else
    result="CRASH (see $log and build-fuzz/crashes/)"
    status=1
  fi
  execs=$(grep -oE "stat::number_of_executed_units: *[0-9]+" "$log" | grep -oE "[0-9]+$" || true)
  [ -n "$execs" ] || execs=$(grep -oE "#[0-9]+" "$log" | tail -1 | tr -d '#' || true)
  printf "fuzz_%-14s %4ss  %10s executions  corpus %5s files  %s\n" "$t" "$seconds" "${execs:-?}" \
    "$(ls "$corpus" | wc -l)" "$result"
done
exit $status
