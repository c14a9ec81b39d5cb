#!/usr/bin/env bash
# The test command: installs what is needed (Debian 12, as root), builds, runs every test.
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
"$here/scripts/setup.sh" RelWithDebInfo
# The C++ style: every file as .clang-format says (scripts/format.sh rewrites them).
"$here/scripts/format.sh" --check
jobs=$(nproc 2>/dev/null || echo 2)
ctest --test-dir "$here/build" --output-on-failure -j"$jobs" --timeout 600
# A short fuzz run of every fuzz target (10 s each, libFuzzer under ASan and UBSan, built with clang
# in build-fuzz/): the test command fails on a crash. The dependencies are installed above.
WIKAF_FUZZ_SKIP_SETUP=1 "$here/scripts/fuzz.sh" 10
