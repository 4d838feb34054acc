#!/usr/bin/env bash
# The bridge's cost on the local pipeline, and the hop it adds (docs/bridge.md, "Measured on
# this machine"): interleaved rounds of a real-time `pipeline run` with the bridge forwarding to
# a `bridge receive` on loopback, then the same run without it, because the machine is shared
# and noisy and only rounds run side by side compare. A round already done (its report.json
# there) is kept, so a stopped run resumes. Writes OUT/summary.json and OUT/summary.md.
#
#   bridge/scripts/overhead.sh [OUT]       (from the repository root, after a release build)
#
# BIN (target/release; copy pipeline, publisher, classifier, recorder and bridge aside so that a
# build does not change them mid-run),
# ROUNDS (3), DURATION (60 s of stream a run), SAMPLES_EVERY (20: the readings of one tick in
# N on Zenoh too; 0 for the predictions only) and PORT (17100, plus the round) set the rest.
set -euo pipefail
OUT=${1:-runs/bridge-overhead}
BIN=${BIN:-target/release}
ROUNDS=${ROUNDS:-3}
DURATION=${DURATION:-60}
SAMPLES_EVERY=${SAMPLES_EVERY:-20}
PORT=${PORT:-17100}
mkdir -p "$OUT"
started=$(date +%s)
runs_done=0
for r in $(seq 1 "$ROUNDS"); do
  d=$OUT/r$r
  for side in with without; do
    [ -f "$d/$side/report.json" ] && continue
    left=$(( (2 * ROUNDS - runs_done) * (DURATION + 5) ))
    if [ "$runs_done" -gt 0 ]; then
      left=$(( ( $(date +%s) - started ) * (2 * ROUNDS - runs_done) / runs_done ))
    fi
    echo "$(date +%T) round $r of $ROUNDS, $side the bridge; about $(( left / 60 + 1 )) min left"
    rm -rf "${d:?}/$side"
    mkdir -p "$d"
    if [ "$side" = with ]; then
      rm -rf "$d/far"
      port=$((PORT + r))
      {
        printf '[bridge]\nrobot = "overhead%s"\n' "$r"
        printf 'args = ["--connect=tcp/127.0.0.1:%s"]\n' "$port"
        [ "$SAMPLES_EVERY" -gt 0 ] && printf 'samples_every = %s\n' "$SAMPLES_EVERY"
      } > "$d/run.toml"
      "$BIN/bridge" receive --robot "overhead$r" --listen "tcp/127.0.0.1:$port" \
        --silence-timeout 30 --out "$d/far" > "$d/far.log" 2>&1 &
      far=$!
      for _ in $(seq 1 150); do grep -q "bridge: recording" "$d/far.log" && break; sleep 0.2; done
      "$BIN/pipeline" run --config "$d/run.toml" --split test --duration "$DURATION" --out "$d/with" \
        > "$d/with.log" 2>&1
      wait "$far"
    else
      "$BIN/pipeline" run --split test --duration "$DURATION" --out "$d/without" > "$d/without.log" 2>&1
    fi
    runs_done=$((runs_done + 1))
  done
done
python3 - "$OUT" "$ROUNDS" <<'PY'
import json, statistics, sys
out, rounds = sys.argv[1], int(sys.argv[2])
rows = []
for r in range(1, rounds + 1):
    d = f"{out}/r{r}"
    with_, without = (json.load(open(f"{d}/{s}/report.json"))["latency_us"] for s in ("with", "without"))
    far = json.load(open(f"{d}/far/receive.json"))
    health = far.get("last_health") or {}
    rows.append({
        "round": r,
        "end_to_end_p50_with": with_["end_to_end"]["p50"], "end_to_end_p99_with": with_["end_to_end"]["p99"],
        "end_to_end_p50_without": without["end_to_end"]["p50"],
        "end_to_end_p99_without": without["end_to_end"]["p99"],
        "local_hop_p50": with_["prediction_transport"]["p50"], "local_hop_p99": with_["prediction_transport"]["p99"],
        "far_hop_p50": far["hop"]["p50_us"], "far_hop_p99": far["hop"]["p99_us"],
        "predictions_local": with_["end_to_end"]["count"], "predictions_far": far["received"],
        "predictions_lost": far["lost"], "predictions_dropped": health.get("dropped"),
        "readings_far": far["samples_received"], "readings_lost": far["samples_lost"],
        "readings_dropped": health.get("samples_dropped"), "readings_overwritten": health.get("samples_overwritten"),
    })
median = lambda key: statistics.median(row[key] for row in rows)
summary = {
    "rounds": rows,
    "medians": {key: median(key) for key in rows[0] if key != "round"},
    "ratio_end_to_end_p50": median("end_to_end_p50_with") / median("end_to_end_p50_without"),
    "ratio_end_to_end_p99": median("end_to_end_p99_with") / median("end_to_end_p99_without"),
    "round_ratios_end_to_end_p99": [row["end_to_end_p99_with"] / row["end_to_end_p99_without"] for row in rows],
    "ratio_far_to_local_hop_p50": median("far_hop_p50") / median("local_hop_p50"),
    "ratio_far_to_local_hop_p99": median("far_hop_p99") / median("local_hop_p99"),
}
json.dump(summary, open(f"{out}/summary.json", "w"), indent=1)
m = summary["medians"]
table = f"""Medians of {rounds} interleaved rounds.

| | with the bridge | without | ratio |
|---|---|---|---|
| end to end p50 (us) | {m['end_to_end_p50_with']:.1f} | {m['end_to_end_p50_without']:.1f} | {summary['ratio_end_to_end_p50']:.2f} |
| end to end p99 (us) | {m['end_to_end_p99_with']:.1f} | {m['end_to_end_p99_without']:.1f} | {summary['ratio_end_to_end_p99']:.2f} |

| hop | p50 us | p99 us |
|---|---|---|
| classifier -> local recorder (shared memory) | {m['local_hop_p50']:.1f} | {m['local_hop_p99']:.1f} |
| classifier -> far receiver (bridge, Zenoh over loopback TCP) | {m['far_hop_p50']:.1f} | {m['far_hop_p99']:.1f} |
| ratio | {summary['ratio_far_to_local_hop_p50']:.1f} | {summary['ratio_far_to_local_hop_p99']:.1f} |

| round | predictions far / local | lost | readings far | readings lost, dropped, overwritten | end-to-end p99 ratio |
|---|---|---|---|---|---|
""" + "".join(
    f"| {row['round']} | {row['predictions_far']} / {row['predictions_local']} | {row['predictions_lost']} "
    f"| {row['readings_far']} | {row['readings_lost']}, {row['readings_dropped']}, {row['readings_overwritten']} "
    f"| {row['end_to_end_p99_with'] / row['end_to_end_p99_without']:.2f} |\n"
    for row in rows)
open(f"{out}/summary.md", "w").write(table)
print(table, end="")
PY
