#!/usr/bin/env bash
# Reproduces docs/foxglove/screenshot.png: a live run of configs/ellipse.toml (`runtime run`,
# so that the latency and fault panels have data too), its run.mcap opened with
# docs/foxglove/layout.json in Foxglove Studio 1.48.0 (npm @foxglove/studio-base, MPL-2.0,
# the newest Studio build on npm) in headless Chromium, played to the end.
#
#   docs/foxglove/screenshot.sh [RUN_DIR]   # default: runs runs/ellipse-asmc-seed1-live
#
# Needs node + npm and a Chromium (Debian: apt-get install chromium; or CHROMIUM=/path). The
# npm packages go into docs/foxglove/.viewer/ (gitignored; VIEWER_DIR to change). A
# documentation tool: not part of .ci/run or tests/run. PLAY_S=S stops at S seconds instead.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
viewer_dir="${VIEWER_DIR:-$here/.viewer}"
out="${OUT:-$here/screenshot.png}"
export CHROMIUM="${CHROMIUM:-$(command -v chromium || command -v chromium-browser || true)}"

# Pinned: the picture and the README say which viewer rendered it.
studio=@foxglove/studio-base@1.48.0
react=17.0.2 # the React that Studio 1.48.0 was built against
playwright=playwright-core@1.66.0

for tool in node npm; do
  command -v "$tool" >/dev/null || { echo "screenshot.sh: $tool not found" >&2; exit 1; }
done
[ -x "$CHROMIUM" ] || { echo "screenshot.sh: no Chromium (apt-get install chromium, or CHROMIUM=...)" >&2; exit 1; }

if [ ! -f "$viewer_dir/node_modules/@foxglove/studio-base/assets/index.js" ]; then
  mkdir -p "$viewer_dir"
  [ -f "$viewer_dir/package.json" ] || echo '{"private": true}' >"$viewer_dir/package.json"
  npm install --prefix "$viewer_dir" --no-audit --no-fund \
    "$studio" "react@$react" "react-dom@$react" "$playwright"
fi

run_dir="${1:-}"
if [ -z "$run_dir" ]; then
  run_dir="$root/runs/ellipse-asmc-seed1-live"
  # Exit 3 is a degraded run (failsafe periods over live.degraded_fraction): it still wrote
  # run.mcap, and the picture shows its faults.
  rc=0
  (cd "$root" && cargo run --release --bin runtime -- run configs/ellipse.toml) || rc=$?
  [ "$rc" -eq 0 ] || [ "$rc" -eq 3 ] || exit "$rc"
fi
[ -f "$run_dir/run.mcap" ] || { echo "screenshot.sh: no $run_dir/run.mcap" >&2; exit 1; }

VIEWER_DIR="$viewer_dir" node "$here/screenshot.mjs" --mcap "$run_dir/run.mcap" --out "$out" \
  ${PLAY_S:+--play-s "$PLAY_S"}
ls -l "$out"
