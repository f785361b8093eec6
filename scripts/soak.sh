#!/usr/bin/env bash
# Soak: the main job (`supervisor --disturbance 10 --record`) for MINUTES, with one
# `--progress 60` line per minute, then a table per minute (RSS of each process, recording
# size and bytes per tick, control and disturbance miss rates) against the host's own
# floor (stalls longer than the budget, `supervisor bench --host-only`, measured first).
#
#   bash scripts/soak.sh MINUTES [--no-record] [--out DIR] [-- more supervisor flags]
#
# Targets (issue "Reliability"): RSS growth after the first minute < 1 MiB per process,
# recording bytes per tick constant, miss rate per minute within the host's stall rate.
set -euo pipefail

usage() {
    echo "usage: bash scripts/soak.sh MINUTES [--no-record] [--out DIR] [-- supervisor flags]" >&2
    exit 2
}
[[ $# -ge 1 ]] || usage
minutes=$1
shift
if ! [[ $minutes =~ ^[0-9]+$ ]] || ((minutes < 1 || minutes > 1440)); then
    echo "error: MINUTES = '$minutes': accepted: an integer in 1..=1440" >&2
    exit 2
fi
record=1
out=soak-$(date -u +%Y%m%dT%H%M%SZ)
extra=()
while [[ $# -gt 0 ]]; do
    case $1 in
    --no-record) record=0 ;;
    --out)
        [[ $# -ge 2 ]] || usage
        out=$2
        shift
        ;;
    --) shift; extra=("$@"); break ;;
    *) echo "error: argument '$1': accepted: --no-record, --out DIR, -- supervisor flags" >&2; exit 2 ;;
    esac
    shift
done

cd "$(dirname "$0")/.."
cargo build --release --workspace
target=$(cargo metadata --format-version 1 --no-deps | python3 -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')
sup=$target/release/supervisor
mkdir -p "$out"

echo "host floor: supervisor bench --host-only --rates 1000 --seconds 30" >&2
"$sup" bench --host-only --rates 1000 --seconds 30 --json "$out/host.json" >"$out/host.txt"

run=("$sup" --disturbance 10 --duration $((minutes * 60)) --progress 60 --summary "$out/summary.json"
    --run-id "soak$$")
((record)) && run+=(--record "$out/run.rrd")
run+=("${extra[@]}")
echo "soak: ${run[*]}" >&2
status=0
"${run[@]}" >"$out/summary.txt" 2> >(tee "$out/progress.log" >&2) || status=$?
wait

python3 - "$out" "$record" <<'EOF'
import json, sys
out, record = sys.argv[1], sys.argv[2] == "1"
rows = []
for line in open(f"{out}/progress.log"):
    if line.startswith("progress "):
        rows.append({k: v for k, v in (kv.split("=", 1) for kv in line.split()[1:])})
host = json.load(open(f"{out}/host.json"))["hard_rate"]["host_stalls_over_budget"][0]
num = lambda r, k: float(r[k]) if r[k] != "-" else float("nan")
lines = [f"soak of {len(rows)} min, {'with' if record else 'without'} --record ({out})",
         "min    ticks  miss %  dmiss %  overruns   RSS KiB: sup  plant   ctrl   rec MiB  B/tick"]
prev_bytes = 0.0
per_tick = []
for i, r in enumerate(rows, 1):
    rec = num(r, "recording_bytes") if record else 0.0
    bpt = (rec - prev_bytes) / max(1.0, num(r, "ticks")) if record else float("nan")
    prev_bytes = rec
    if i > 1 and record:
        per_tick.append(bpt)
    lines.append(f"{i:>3} {r['ticks']:>8} {float(r['miss_pct']):>7.3f} {float(r['disturbance_miss_pct']):>8.3f} "
                 f"{r['overruns']:>9} {r['rss_kib_supervisor']:>13} {r['rss_kib_plant']:>6} {r['rss_kib_controller']:>6} "
                 f"{rec / 2**20:>9.1f} {bpt:>7.1f}")
if len(rows) >= 2:
    lines.append("RSS growth after the first minute (max − minute 1, target < 1024 KiB): " + ", ".join(
        f"{p} {max(num(r, 'rss_kib_' + p) for r in rows[1:]) - num(rows[0], 'rss_kib_' + p):.0f} KiB"
        for p in ("supervisor", "plant", "controller")))
    if per_tick:
        lines.append(f"recording bytes per tick after the first minute: {min(per_tick):.1f} .. {max(per_tick):.1f}")
worst = max((float(r["miss_pct"]) for r in rows), default=float("nan"))
worst_d = max((float(r["disturbance_miss_pct"]) for r in rows), default=float("nan"))
lines.append(f"worst minute: control misses {worst:.3f} %, disturbance misses {worst_d:.3f} %; host stalls > budget "
             f"({host['budget_us']:.0f} µs) {100 * host['per_tick']:.3f} % of ticks (30 s probe before the soak)")
text = "\n".join(lines)
print(text)
open(f"{out}/soak.txt", "w").write(text + "\n")
EOF
exit "$status"
