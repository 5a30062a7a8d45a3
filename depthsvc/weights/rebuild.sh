#!/bin/sh
# Rebuild the shipped depth checkpoint from nothing: one command, `sh depthsvc/weights/rebuild.sh`.
# 1. Renders the data set, trains the weighted (eq. 3.20) and the equal-weight model side by side
#    on the same data and seed (one torch thread each) and evaluates both on the held-out test
#    split into docs/depth/ (the ablation). Schedule: 2000 steps (2e-4 until step 1666, then
#    1e-4), resumed to 2400 (1e-4).
# 2. Fine-tunes the weighted model on close-approach flights (docs/DEPTH.md, "Near range"),
#    in the four stages it was trained in (each stage's --steps sets its learning-rate switch),
#    evaluates it beside the 2400-step model into docs/depth/finetune/, and ships it.
# Every step is resumable: rerun after a stop.
set -e
cd "$(dirname "$0")/../.."
ODA=${ODA:-.venv/bin/oda}

train() {  # $1 = weighted | equal
    for steps in 2000 2400; do
        $ODA depth train --data data/depth --out "runs/depth/$1" --weights "$1" --steps "$steps"
    done
}
$ODA depth dataset --out data/depth
mkdir -p runs/depth
train weighted > runs/depth/weighted.log 2>&1 &
WEIGHTED=$!
train equal
wait "$WEIGHTED" || { echo "weighted run failed: see runs/depth/weighted.log"; exit 1; }
$ODA depth eval weighted=runs/depth/weighted/depth.safetensors equal=runs/depth/equal/depth.safetensors \
    --data data/depth --out docs/depth

$ODA depth dataset --out data/depth-close --look-ahead 0.6 --turn-within 0.3 --min-clearance 0.4
if [ ! -f runs/depth/close/state.safetensors ]; then
    mkdir -p runs/depth/close
    cp runs/depth/weighted/state.safetensors runs/depth/weighted/depth.safetensors runs/depth/close/
fi
for steps in 3400 5400 7400 9400; do
    $ODA depth train --data data/depth-close --out runs/depth/close --weights weighted --steps "$steps"
done
$ODA depth eval s2400=runs/depth/weighted/depth.safetensors close=runs/depth/close/depth.safetensors \
    --data data/depth --out docs/depth/finetune
cp runs/depth/close/depth.safetensors depthsvc/weights/depth.safetensors
echo "shipped: depthsvc/weights/depth.safetensors (tables: docs/depth/depth_eval.md, docs/depth/finetune/)"
