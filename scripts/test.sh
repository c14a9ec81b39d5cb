#!/usr/bin/env bash
# The test command: installs what is needed (Debian 12, as root), builds, runs every test.
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
"$here/scripts/setup.sh" RelWithDebInfo
# The C++ style: every file as .clang-format says (scripts/format.sh rewrites them).
"$here/scripts/format.sh" --check
jobs=$(nproc 2>/dev/null || echo 2)
# A short fuzz run of every fuzz target follows the tests (10 s each, libFuzzer under ASan and UBSan,
# built with clang in build-fuzz/): the test command fails on a crash. Its build runs beside the
# tests at the lowest priority: the tests mostly wait on their servers (ctest keeps about 40 % of
# two cores busy), so the build takes the idle time, not theirs. The dependencies are installed above.
# It runs as a process group of its own in this session (set -m), stopped as one when this script
# ends early; if this script is killed outright, the build stops itself (WIKAF_FUZZ_OWNER_PID).
fuzz_log="$here/build/fuzz-build.log"
set -m
WIKAF_FUZZ_SKIP_SETUP=1 WIKAF_FUZZ_OWNER_PID=$$ nice -n 19 "$here/scripts/fuzz.sh" --build >"$fuzz_log" 2>&1 </dev/null &
fuzz_build=$!
set +m
trap 'kill -- -"$fuzz_build" 2>/dev/null || true' EXIT
ctest --test-dir "$here/build" --output-on-failure -j"$jobs" --timeout 600
if ! wait "$fuzz_build"; then
  echo "test: the fuzz build failed ($fuzz_log):" >&2
  tail -n 40 "$fuzz_log" >&2
  exit 1
fi
trap - EXIT
WIKAF_FUZZ_SKIP_SETUP=1 "$here/scripts/fuzz.sh" 10
