#!/usr/bin/env bash
# The README's picture of the report: write WS/report.html and photograph its top in headless
# Chromium (software WebGL, no network).   bash scripts/report_screenshot.sh WS docs/report.png
set -euo pipefail
ws=${1:?usage: report_screenshot.sh WS OUT.png}
out=${2:?usage: report_screenshot.sh WS OUT.png}
genanalysis report --workspace "$ws"
profile=$(mktemp -d)
trap 'rm -rf "$profile"' EXIT
chromium --headless --no-sandbox --disable-gpu --enable-unsafe-swiftshader --use-angle=swiftshader \
  --host-resolver-rules="MAP * ~NOTFOUND" --user-data-dir="$profile" --virtual-time-budget=20000 \
  --window-size=1200,1500 --screenshot="$(realpath -m "$out")" "file://$(realpath "$ws")/report.html#selftest" \
  2>/dev/null
echo "wrote $out"
