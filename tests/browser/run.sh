#!/usr/bin/env bash
# ctest Browser.Viewer: the viewer page (web/) in headless Chromium against `mipcast serve` (viewer.test.mjs).
# Needs node and Debian's chromium (scripts/install-deps.sh); without them it exits 77, which ctest reports as
# skipped. Installs puppeteer-core, pinned in package-lock.json, with `npm ci` when node_modules is missing.
# Environment: MIPCAST_EXE (required), CHROMIUM (default /usr/bin/chromium), MIPCAST_BROWSER_OUT (screenshot dir).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
skip() {
  echo "Browser.Viewer: skipped: $* (scripts/install-deps.sh installs it)"
  exit 77
}
command -v node >/dev/null || skip "node not found"
[ -x "${CHROMIUM:-/usr/bin/chromium}" ] || skip "chromium not found at ${CHROMIUM:-/usr/bin/chromium}"
if [ ! -d "$here/node_modules/puppeteer-core" ]; then
  command -v npm >/dev/null || skip "npm not found"
  echo "Browser.Viewer: npm ci --prefix tests/browser"
  npm ci --prefix "$here" --no-audit --no-fund --loglevel=error
fi
exec node --test --test-reporter=spec "$here/viewer.test.mjs"
