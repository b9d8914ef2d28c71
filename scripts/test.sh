#!/usr/bin/env bash
# Installs everything the test suite needs (Python packages; Chromium for the browser test) and runs it.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! command -v chromium >/dev/null 2>&1 && command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) \
    || echo "warning: could not install chromium; the browser test will fail" >&2
fi
python -m pip install -q -e '.[test]'
rerun analytics disable >/dev/null 2>&1 || true
python -m pytest "$@"
