#!/usr/bin/env bash
# The run command: installs what is needed (Debian 12, as root), builds, and runs the main job.
# Until the networked service lands, the main job is a simulated walk of the vienna-tg2 scenario,
# printed as estimates with a summary. Extra arguments go to `wikaf simulate`.
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
"$here/scripts/setup.sh" RelWithDebInfo
exec "$here/build/server/wikaf" simulate --estimate "$@"
