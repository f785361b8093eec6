#!/usr/bin/env bash
# Regenerates the README's viewer pictures with the headless Rerun viewer (Vulkan
# software rendering), exactly as a user opening the files sees them:
#   docs/viewer-disturbance-10.png  the main job (`supervisor --disturbance 10`, live, 10 s)
#   docs/viewer-sim-vs-live.png     `supervisor compare` of `sim` and that live run
#   docs/viewer-tune.png            a live run changed at about 8 s with `supervisor tune`
# Needs: apt-get install mesa-vulkan-drivers libvulkan1; pip install rerun-sdk==0.36.3.
# Usage: scripts/screenshot.sh [OUT_DIR]   (default docs/)
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${CMM_VENV:-$HOME/.cache/cmm-loop-venv}"
rerun="${RERUN_CLI:-$venv/bin/rerun}"
out="${1:-docs}"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
bin="${CARGO_TARGET_DIR:-target}/release"

shot() { # FILE.rrd PICTURE.png
    # The viewer does not replace an existing picture: write a new one, then move it.
    local new="$tmp/$(basename "$2")"
    XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}" \
    VK_ICD_FILENAMES=/usr/share/vulkan/icd.d/lvp_icd.x86_64.json RUST_LOG=error \
        "$rerun" "$1" --headless --renderer vulkan --bind 127.0.0.1 \
        --window-size 1600x1000 --screenshot-to "$new"
    [ -s "$new" ] || { echo "no screenshot of $1" >&2; exit 1; }
    mv "$new" "$2"
    echo "wrote $2"
}

cargo build --release --workspace
"$bin/supervisor" --disturbance 10 --duration 10 --record "$tmp/live.rrd" > "$tmp/live.txt"
grep "deadline misses" "$tmp/live.txt" || true
"$bin/supervisor" sim --disturbance 10 --duration 10 --record "$tmp/sim.rrd" > /dev/null
"$bin/supervisor" compare "$tmp/sim.rrd" "$tmp/live.rrd" --out "$tmp/both.rrd" > /dev/null
"$bin/supervisor" --disturbance 10 --duration 20 --run-id shot-tune --record "$tmp/tuned.rrd" > /dev/null &
sleep 8
"$bin/supervisor" tune --run-id shot-tune --kd 300
wait
shot "$tmp/live.rrd" "$out/viewer-disturbance-10.png"
shot "$tmp/both.rrd" "$out/viewer-sim-vs-live.png"
shot "$tmp/tuned.rrd" "$out/viewer-tune.png"
