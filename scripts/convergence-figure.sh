#!/usr/bin/env bash
# Regenerates docs/convergence.svg: IV.A on the exciting trajectory for 60 s in `sim`,
# with the paper's gains and with `--gains excitation` (at 1 and 4 kHz); the worst
# estimate error max_i |â_i/a_i − 1| against time, on a log axis, with the 3 % line the
# test asserts over 30–60 s. Drawn by the supervisor itself (`supervisor figure convergence`).
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-docs/convergence.svg}"
cargo build --release --workspace
target=$(cargo metadata --format-version 1 --no-deps | python3 -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')
"$target/release/supervisor" figure convergence --out "$out"
rm -f "${out%.svg}.png"    # the docs keep the SVG
