#!/usr/bin/env bash
# Benchmarks: builds in Release (build-release/) and prints the figures. Not part of the tests.
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
"$here/scripts/setup.sh" RelWithDebInfo >/dev/null  # installs the packages if missing
cmake -S "$here" -B "$here/build-release" -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$here/build-release" -j"$(nproc)" --target wikaf_bench_engine
"$here/build-release/tests/bench/wikaf_bench_engine"
if [ -x "$here/build-release/tests/clips/wikaf_bench_prefilter" ] || cmake --build "$here/build-release" --target wikaf_bench_prefilter >/dev/null 2>&1; then
  echo
  "$here/build-release/tests/clips/wikaf_bench_prefilter"
fi
