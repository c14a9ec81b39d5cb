#!/usr/bin/env bash
# Installs every build and test dependency from Debian 12's packages, then configures and builds.
# Usage: scripts/setup.sh [Release|Debug|RelWithDebInfo]   (build tree: build/)
# Idempotent: packages already present are skipped by apt; the build is incremental.
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build_type=${1:-RelWithDebInfo}

packages=(
  build-essential cmake pkg-config ca-certificates git
  libeigen3-dev libgeographiclib-dev libclips-dev
  libcpp-httplib-dev nlohmann-json3-dev libsqlite3-dev libzstd-dev
  libboost-dev libboost-system-dev libssl-dev openssl libcli11-dev python3
  python3-gpxpy
  libgtest-dev libgmock-dev
  clang-format
  postgresql-15 libpq-dev haproxy
  curl procps
)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
# The dashboard (clients/dashboard) and its browser tests: Node.js with npm, and Debian's chromium.
# A node/npm already on the PATH (e.g. NodeSource's nodejs, which brings npm) is kept.
command -v node >/dev/null 2>&1 || missing+=(nodejs)
command -v npm >/dev/null 2>&1 || missing+=(npm)
[ -x /usr/bin/chromium ] || missing+=(chromium)
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" -ne 0 ]; then echo "setup: need root to install: ${missing[*]}" >&2; exit 1; fi
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

# The contract tools need Node.js 20.19 or later, and Debian 12's nodejs is 18.19: then Node.js 20
# comes from the npm registry's node-linux-<arch> package (the binary ships inside it) and is linked
# as /usr/local/bin/node, ahead of /usr/bin on root's PATH. A newer node already there is kept.
node_recent() {
  node -e 'const [a, b] = process.versions.node.split(".").map(Number); process.exit(a > 20 || (a === 20 && b >= 19) ? 0 : 1)' 2>/dev/null
}
if ! node_recent; then
  if [ "$(id -u)" -ne 0 ]; then echo "setup: need root to install Node.js 20 (node $(node --version 2>/dev/null) is too old)" >&2; exit 1; fi
  case "$(uname -m)" in
    x86_64) node_arch=x64 ;;
    aarch64) node_arch=arm64 ;;
    *) echo "setup: no Node.js 20 package for $(uname -m)" >&2; exit 1 ;;
  esac
  npm install --prefix /usr/local/lib/wikaf-node --no-save --no-audit --no-fund --loglevel=error \
    "node-linux-$node_arch@20.20.2"
  ln -sf "/usr/local/lib/wikaf-node/node_modules/node-linux-$node_arch/bin/node" /usr/local/bin/node
  hash -r
  node_recent || { echo "setup: Node.js 20 did not install (node is $(node --version))" >&2; exit 1; }
fi

# PostgreSQL refuses to run as root: the tests' and the local cluster's private servers
# (scripts/pg_local.sh) run as this unprivileged system user when started by root.
if [ "$(id -u)" -eq 0 ] && ! id -u wikaf-pg >/dev/null 2>&1; then
  useradd --system --no-create-home --home-dir /nonexistent --shell /usr/sbin/nologin wikaf-pg
fi

# The dashboard's npm packages (package-lock.json, from the npm registry), when the lock changed.
dash="$here/clients/dashboard"
if [ ! -f "$dash/node_modules/.package-lock.json" ] || [ "$dash/package-lock.json" -nt "$dash/node_modules/.package-lock.json" ]; then
  (cd "$dash" && npm ci --no-audit --no-fund --loglevel=error)
fi

# The contract tools (tools/contract: the OpenAPI linter, the AsyncAPI validator, Prism; pinned by
# package-lock.json) that tests/contract runs, when the lock changed.
contract="$here/tools/contract"
if [ ! -f "$contract/node_modules/.package-lock.json" ] || [ "$contract/package-lock.json" -nt "$contract/node_modules/.package-lock.json" ]; then
  # No install scripts: none of these tools needs one, and two would reach outside the folder (an
  # analytics ping of @scarf/scarf, the AsyncAPI CLI's shell completion appended to ~/.bashrc).
  (cd "$contract" && npm ci --ignore-scripts --no-audit --no-fund --loglevel=error)
fi

jobs=$(nproc 2>/dev/null || echo 2)
cmake -S "$here" -B "$here/build" -DCMAKE_BUILD_TYPE="$build_type" >/dev/null
cmake --build "$here/build" -j"$jobs"
