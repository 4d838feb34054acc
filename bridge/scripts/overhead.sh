#!/usr/bin/env bash
# The bridge's cost on the local pipeline, and the hop it adds (docs/bridge.md, "Measured on
# this machine"): interleaved rounds of a real-time `pipeline run` with the bridge forwarding to
# a `bridge receive` on loopback, with TLS=1 the same over mutual TLS (certificates made with
# openssl in OUT/certs), then the same run without it, because the machine is shared and noisy
# and only rounds run side by side compare. A round already done (its report.json there) is
# kept, so a stopped run resumes. Writes OUT/summary.json and OUT/summary.md.
#
#   bridge/scripts/overhead.sh [OUT]       (from the repository root, after a release build)
#
# BIN (target/release; copy pipeline, publisher, classifier, recorder and bridge aside so that a
# build does not change them mid-run),
# ROUNDS (3), DURATION (60 s of stream a run), SAMPLES_EVERY (20: the readings of one tick in
# N on Zenoh too; 0 for the predictions only), PORT (17100, plus the round; TLS rounds 17200
# plus the round) and NICE (the bridge's --nice; its default when unset) set the rest.
set -euo pipefail
OUT=${1:-runs/bridge-overhead}
BIN=${BIN:-target/release}
ROUNDS=${ROUNDS:-3}
DURATION=${DURATION:-60}
SAMPLES_EVERY=${SAMPLES_EVERY:-20}
PORT=${PORT:-17100}
TLS=${TLS:-0}
sides="with without"
[ "$TLS" = 1 ] && sides="with tls without"
runs=$(( ROUNDS * $(echo "$sides" | wc -w) ))
mkdir -p "$OUT"
certs=$OUT/certs
if [ "$TLS" = 1 ] && [ ! -f "$certs/far.pem" ]; then
  mkdir -p "$certs"
  key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; }
  key "$certs/ca.key"
  openssl req -x509 -key "$certs/ca.key" -out "$certs/ca.pem" -days 30 -subj "/CN=overhead CA"
  # The robot's common name is its name; both for loopback.
  for name in overhead far; do
    key "$certs/$name.key"
    openssl req -new -key "$certs/$name.key" -subj "/CN=$name" -out "$certs/$name.csr"
    printf 'subjectAltName=IP:127.0.0.1,DNS:localhost\nextendedKeyUsage=serverAuth,clientAuth\n' \
      > "$certs/$name.ext"
    openssl x509 -req -in "$certs/$name.csr" -CA "$certs/ca.pem" -CAkey "$certs/ca.key" \
      -CAcreateserial -days 30 -extfile "$certs/$name.ext" -out "$certs/$name.pem" 2>/dev/null
  done
fi
started=$(date +%s)
runs_done=0
for r in $(seq 1 "$ROUNDS"); do
  d=$OUT/r$r
  for side in $sides; do
    [ -f "$d/$side/report.json" ] && continue
    left=$(( (runs - runs_done) * (DURATION + 5) ))
    if [ "$runs_done" -gt 0 ]; then
      left=$(( ( $(date +%s) - started ) * (runs - runs_done) / runs_done ))
    fi
    echo "$(date +%T) round $r of $ROUNDS, $side the bridge; about $(( left / 60 + 1 )) min left"
    rm -rf "${d:?}/$side"
    mkdir -p "$d"
    if [ "$side" != without ]; then
      rm -rf "${d:?}/far-$side"
      if [ "$side" = tls ]; then
        scheme=tls port=$((PORT + 100 + r)) robot=overhead
        far_tls=(--tls-ca "$certs/ca.pem" --tls-cert "$certs/far.pem" --tls-key "$certs/far.key")
      else
        scheme=tcp port=$((PORT + r)) robot=overhead$r far_tls=()
      fi
      {
        printf '[bridge]\nrobot = "%s"\n' "$robot"
        printf 'args = ["--connect=%s/127.0.0.1:%s"%s]\n' "$scheme" "$port" "${NICE:+, \"--nice=$NICE\"}"
        [ "$SAMPLES_EVERY" -gt 0 ] && printf 'samples_every = %s\n' "$SAMPLES_EVERY"
        if [ "$side" = tls ]; then
          printf 'tls_ca = "%s"\ntls_cert = "%s"\ntls_key = "%s"\n' \
            "$certs/ca.pem" "$certs/overhead.pem" "$certs/overhead.key"
        fi
      } > "$d/$side.toml"
      "$BIN/bridge" receive --robot "$robot" --listen "$scheme/127.0.0.1:$port" "${far_tls[@]}" \
        --silence-timeout 30 --out "$d/far-$side" > "$d/far-$side.log" 2>&1 &
      far=$!
      for _ in $(seq 1 150); do grep -q "bridge: recording" "$d/far-$side.log" && break; sleep 0.2; done
      "$BIN/pipeline" run --config "$d/$side.toml" --split test --duration "$DURATION" --out "$d/$side" \
        > "$d/$side.log" 2>&1
      wait "$far"
    else
      "$BIN/pipeline" run --split test --duration "$DURATION" --out "$d/without" > "$d/without.log" 2>&1
    fi
    runs_done=$((runs_done + 1))
  done
done
python3 - "$OUT" "$ROUNDS" "$TLS" <<'PY'
import json, statistics, sys
out, rounds, tls = sys.argv[1], int(sys.argv[2]), sys.argv[3] == "1"
bridged = ["with", "tls"] if tls else ["with"]
rows = []
for r in range(1, rounds + 1):
    d = f"{out}/r{r}"
    latency = {s: json.load(open(f"{d}/{s}/report.json"))["latency_us"] for s in bridged + ["without"]}
    row = {"round": r}
    for s in bridged + ["without"]:
        row[f"end_to_end_p50_{s}"] = latency[s]["end_to_end"]["p50"]
        row[f"end_to_end_p99_{s}"] = latency[s]["end_to_end"]["p99"]
    for s in bridged:
        far = json.load(open(f"{d}/far-{s}/receive.json"))
        health = far.get("last_health") or {}
        row.update({
            f"local_hop_p50_{s}": latency[s]["prediction_transport"]["p50"],
            f"local_hop_p99_{s}": latency[s]["prediction_transport"]["p99"],
            f"far_hop_p50_{s}": far["hop"]["p50_us"], f"far_hop_p99_{s}": far["hop"]["p99_us"],
            f"predictions_local_{s}": latency[s]["end_to_end"]["count"], f"predictions_far_{s}": far["received"],
            f"predictions_lost_{s}": far["lost"], f"predictions_dropped_{s}": health.get("dropped"),
            f"readings_far_{s}": far["samples_received"], f"readings_lost_{s}": far["samples_lost"],
            f"readings_dropped_{s}": health.get("samples_dropped"),
            f"readings_overwritten_{s}": health.get("samples_overwritten"),
        })
    rows.append(row)
median = lambda key: statistics.median(row[key] for row in rows)
m = {key: median(key) for key in rows[0] if key != "round"}
summary = {"rounds": rows, "medians": m}
for s in bridged:
    for q in ("p50", "p99"):
        summary[f"ratio_end_to_end_{q}_{s}"] = m[f"end_to_end_{q}_{s}"] / m[f"end_to_end_{q}_without"]
        summary[f"ratio_far_to_local_hop_{q}_{s}"] = m[f"far_hop_{q}_{s}"] / m[f"local_hop_{q}_{s}"]
    summary[f"round_ratios_end_to_end_p99_{s}"] = [
        row[f"end_to_end_p99_{s}"] / row["end_to_end_p99_without"] for row in rows]
if tls:
    for q in ("p50", "p99"):
        summary[f"ratio_far_hop_{q}_tls_to_tcp"] = m[f"far_hop_{q}_tls"] / m[f"far_hop_{q}_with"]
json.dump(summary, open(f"{out}/summary.json", "w"), indent=1)
name = {"with": "with the bridge", "tls": "with the bridge over TLS"}
table = f"Medians of {rounds} interleaved rounds.\n\n| end to end, us | " + " | ".join(
    f"{name[s]} | ratio" for s in bridged) + " | without |\n|---|" + "---|---|" * len(bridged) + "---|\n"
for q in ("p50", "p99"):
    table += f"| {q} | " + " | ".join(
        f"{m[f'end_to_end_{q}_{s}']:.1f} | {summary[f'ratio_end_to_end_{q}_{s}']:.2f}" for s in bridged
    ) + f" | {m[f'end_to_end_{q}_without']:.1f} |\n"
table += "\n| hop, us | p50 | p99 |\n|---|---|---|\n"
table += f"| classifier -> local recorder (shared memory) | {m['local_hop_p50_with']:.1f} | {m['local_hop_p99_with']:.1f} |\n"
for s in bridged:
    link = "TLS" if s == "tls" else "TCP"
    table += f"| classifier -> far receiver (bridge, Zenoh over loopback {link}) | {m[f'far_hop_p50_{s}']:.1f} | {m[f'far_hop_p99_{s}']:.1f} |\n"
if tls:
    table += f"| far hop, TLS / TCP | {summary['ratio_far_hop_p50_tls_to_tcp']:.2f} | {summary['ratio_far_hop_p99_tls_to_tcp']:.2f} |\n"
table += "\n| round | side | predictions far / local | lost | readings far | readings lost, dropped, overwritten | end-to-end p99 ratio |\n|---|---|---|---|---|---|---|\n"
for row in rows:
    for s in bridged:
        table += (f"| {row['round']} | {s} | {row[f'predictions_far_{s}']} / {row[f'predictions_local_{s}']} "
                  f"| {row[f'predictions_lost_{s}']} | {row[f'readings_far_{s}']} "
                  f"| {row[f'readings_lost_{s}']}, {row[f'readings_dropped_{s}']}, {row[f'readings_overwritten_{s}']} "
                  f"| {row[f'end_to_end_p99_{s}'] / row['end_to_end_p99_without']:.2f} |\n")
open(f"{out}/summary.md", "w").write(table)
print(table, end="")
PY
