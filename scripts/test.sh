#!/usr/bin/env bash
# Sets up everything the tests need on a fresh machine, then runs the whole suite.
#   - Python packages: requirements-test.txt (includes requirements.txt)
#   - Debian's headless Chromium for the real-browser UI test (never a downloaded browser:
#     Playwright drives /usr/bin/chromium)
# Usage: bash scripts/test.sh [extra pytest args]
set -euo pipefail
cd "$(dirname "$0")/.."
if ! command -v chromium >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ]; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
  else
    sudo apt-get update -qq && sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
  fi
fi
python3 -m pip install --quiet --disable-pip-version-check -r requirements-test.txt
exec python3 -m pytest -q "$@"
