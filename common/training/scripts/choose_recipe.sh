#!/usr/bin/env bash
# Chooses a training recipe on the validation split only: trains one network per candidate
# recipe with `terrain train` and tabulates each run's best validation Acc and Acc_min (the
# test split is evaluated by `terrain train` too, and left out of the table on purpose).
#
#   common/training/scripts/choose_recipe.sh DATA OUT_DIR EPOCHS 'NAME:FLAGS' ...
#   common/training/scripts/choose_recipe.sh synthetic:0 runs/recipe 15 'none:' 'shift8:--aug-shift 8'
#
# Extra `terrain train` options (the model, --no-mal, --patience) come from TRAIN_ARGS. A stopped
# run continues: a finished candidate is skipped, one in progress resumes from its checkpoint.
# Writes OUT_DIR/recipes.md and OUT_DIR/recipes.json.
set -euo pipefail

if [ $# -lt 4 ]; then
    sed -n '2,11p' "$0" >&2
    exit 2
fi
data=$1 out=$2 epochs=$3
shift 3
terrain=${TERRAIN:-target/release/terrain}
mkdir -p "$out"

names=()
for candidate in "$@"; do
    name=${candidate%%:*}
    flags=${candidate#*:}
    names+=("$name")
    model="$out/$name.onnx"
    if [ -f "$model" ]; then
        echo "== $name: done before, kept" >&2
        continue
    fi
    resume=()
    [ -f "$out/$name.checkpoint/state.json" ] && resume=(--resume)
    echo "== $name: terrain train ${TRAIN_ARGS:-} $flags" >&2
    # shellcheck disable=SC2086 # the flags are words on purpose
    "$terrain" train --data "$data" --epochs "$epochs" --out "$model" ${TRAIN_ARGS:-} $flags "${resume[@]}"
done

python3 - "$out" "${names[@]}" <<'EOF'
import json, sys
out, names = sys.argv[1], sys.argv[2:]
rows = []
for name in names:
    record = json.load(open(f"{out}/{name}.json"))
    best = record["history"][record["best_epoch"]]
    rows.append({
        "recipe": name,
        "augmentation": record["train"].get("augmentation", {}),
        "best_epoch": record["best_epoch"],
        "epochs_run": record["epochs_run"],
        "validation_accuracy": best["validation_accuracy"],
        "validation_acc_min": best["validation_acc_min"],
        "training_seconds": record["training_seconds"],
    })
json.dump(rows, open(f"{out}/recipes.json", "w"), indent=2)
lines = ["| recipe | best epoch / run | val Acc % | val Acc_min % | training s |", "|---|---|---|---|---|"]
for r in rows:
    lines.append(f"| {r['recipe']} | {r['best_epoch']} / {r['epochs_run']} | {100 * r['validation_accuracy']:.1f} "
                 f"| {100 * r['validation_acc_min']:.1f} | {r['training_seconds']:.0f} |")
open(f"{out}/recipes.md", "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
EOF
