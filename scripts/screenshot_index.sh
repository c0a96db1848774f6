#!/usr/bin/env bash
# Screenshot a report page in headless Chromium: the check that reports/index.html shows both
# tables and every figure in a real browser.
#
#   scripts/screenshot_index.sh [PAGE] [PNG]    # defaults: reports/index.html, index.png
#
# Needs Debian's chromium (apt-get install -y chromium); nothing is fetched from the network.
set -euo pipefail
page=$(realpath "${1:-reports/index.html}")
png=$(realpath -m "${2:-index.png}")
browser=$(command -v chromium || command -v chromium-browser || true)
if [ -z "$browser" ]; then
  echo "chromium not found: apt-get install -y chromium" >&2
  exit 1
fi
profile=$(mktemp -d)
trap 'rm -rf "$profile"' EXIT
"$browser" --headless --no-sandbox --disable-gpu --disable-background-networking \
  --disable-component-update --disable-sync --no-first-run --user-data-dir="$profile" \
  --hide-scrollbars --screenshot="$png" --window-size=1280,5600 "file://$page" 2>/dev/null
echo "wrote $png"
