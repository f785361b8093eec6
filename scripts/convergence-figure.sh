#!/usr/bin/env bash
# Regenerates docs/convergence.svg: IV.A on the exciting trajectory for 30 s in `sim`,
# with the paper's gains and with `--gains excitation` (at 1 and 4 kHz); the worst estimate error
# max_i |â_i/a_i − 1| against time, on a log axis, with the 2 % line the test asserts.
# Needs only the workspace and Python 3 (the SVG is written by hand, no plotting library).
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-docs/convergence.svg}"
dir="$(mktemp -d)"
trap 'rm -rf "$dir"' EXIT

cargo build --release --workspace
target=$(cargo metadata --format-version 1 --no-deps | python3 -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')
for run in paper:1000 excitation:1000 excitation:4000; do
    g=${run%:*} rate=${run#*:}
    "$target/release/supervisor" sim --controller multi-input --trajectory exciting --duration 30 \
        --gains "$g" --rate "$rate" --trace "$dir/$g-$rate.csv" --summary "$dir/$g-$rate.json" >/dev/null
done

python3 - "$dir" "$out" <<'EOF'
import csv, json, math, sys
d, out = sys.argv[1], sys.argv[2]
W, H, L, R, T, B = 800, 420, 70, 20, 40, 50
lo, hi = -3.0, 1.0                      # log10 of the error: 0.1 % .. 1000 %
x = lambda t: L + (W - L - R) * t / 30.0
y = lambda e: T + (H - T - B) * (hi - max(lo, min(hi, math.log10(max(e, 1e-12))))) / (hi - lo)
parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" font-family="sans-serif" font-size="12">',
         f'<rect width="{W}" height="{H}" fill="white"/>',
         f'<text x="{W/2}" y="22" text-anchor="middle" font-size="14">IV.A on `exciting`, sim, â(0) = 0.5 a: worst estimate error max_i |â_i/a_i − 1|</text>']
for k in range(int(lo), int(hi) + 1):
    yy = y(10 ** k)
    parts.append(f'<line x1="{L}" y1="{yy}" x2="{W-R}" y2="{yy}" stroke="#ddd"/>')
    parts.append(f'<text x="{L-6}" y="{yy+4}" text-anchor="end">{100 * 10**k:g} %</text>')
for t in range(0, 31, 5):
    parts.append(f'<line x1="{x(t)}" y1="{T}" x2="{x(t)}" y2="{H-B}" stroke="#eee"/>')
    parts.append(f'<text x="{x(t)}" y="{H-B+16}" text-anchor="middle">{t}</text>')
parts.append(f'<text x="{W/2}" y="{H-12}" text-anchor="middle">t [s]</text>')
parts.append(f'<line x1="{L}" y1="{y(0.02)}" x2="{W-R}" y2="{y(0.02)}" stroke="black" stroke-dasharray="6,4"/>')
parts.append(f'<text x="{x(1)}" y="{y(0.02)+15}">2 % (the test, at 30 s)</text>')
runs = [("paper-1000", "#c0392b", "--gains paper (1 kHz)"),
        ("excitation-1000", "#2471a3", "--gains excitation (1 kHz)"),
        ("excitation-4000", "#27ae60", "--gains excitation --rate 4000")]
for n, (name, color, label) in enumerate(runs):
    a = [e["truth"] for e in json.load(open(f"{d}/{name}.json"))["tracking"]["estimates"]]
    pts = []
    with open(f"{d}/{name}.csv") as f:
        for i, r in enumerate(csv.DictReader(f)):
            if float(r["t"]) * 100 % 5 > 1e-6 and i:     # a point every 50 ms
                continue
            err = max(abs(float(r[f"ahat{j+1}"]) / a[j] - 1) for j in range(10))
            pts.append(f"{x(float(r['t'])):.1f},{y(err):.1f}")
    parts.append(f'<polyline fill="none" stroke="{color}" stroke-width="2" points="{" ".join(pts)}"/>')
    ly = 330 + 18 * n
    parts.append(f'<line x1="{L+12}" y1="{ly-4}" x2="{L+37}" y2="{ly-4}" stroke="{color}" stroke-width="2"/>')
    parts.append(f'<text x="{L+42}" y="{ly}">{label}</text>')
parts.append("</svg>")
open(out, "w").write("\n".join(parts) + "\n")
print("wrote", out)
EOF
