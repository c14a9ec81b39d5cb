#!/usr/bin/env bash
# The test command: installs what is needed (Debian 12, as root), builds, runs every test.
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
"$here/scripts/setup.sh" RelWithDebInfo
jobs=$(nproc 2>/dev/null || echo 2)
ctest --test-dir "$here/build" --output-on-failure -j"$jobs" --timeout 600
