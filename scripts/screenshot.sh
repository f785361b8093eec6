#!/usr/bin/env bash
# Regenerates docs/viewer-disturbance-10.png: records the paper's IV.B run live
# (`supervisor --disturbance 10`) and renders the Rerun viewer headless (Vulkan software
# rendering) exactly as a user opening the file sees it.
# Needs: apt-get install mesa-vulkan-drivers libvulkan1; pip install rerun-sdk==0.36.3.
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${CMM_VENV:-$HOME/.cache/cmm-loop-venv}"
rerun="${RERUN_CLI:-$venv/bin/rerun}"
out="${1:-docs/viewer-disturbance-10.png}"
rrd="$(mktemp -d)/run.rrd"

cargo build --release --workspace
./target/release/supervisor --disturbance 10 --duration 10 --record "$rrd"
XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}" \
VK_ICD_FILENAMES=/usr/share/vulkan/icd.d/lvp_icd.x86_64.json RUST_LOG=error \
    "$rerun" "$rrd" --headless --renderer vulkan --bind 127.0.0.1 \
    --window-size 1600x1000 --screenshot-to "$out"
rm -f "$rrd"
echo "wrote $out"
