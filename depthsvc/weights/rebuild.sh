#!/bin/sh
# Rebuild the shipped depth checkpoint from nothing: one command, `sh depthsvc/weights/rebuild.sh`.
# Renders the data set, trains the weighted (eq. 3.20) and the equal-weight model side by side
# on the same data and seed (one torch thread each), evaluates both on the held-out test split
# into docs/depth/, and ships the weighted model. Every step is resumable: rerun after a stop.
# The shipped schedule: 2000 steps (2e-4 until step 1666, then 1e-4), resumed to 2400 (1e-4).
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
cp runs/depth/weighted/depth.safetensors depthsvc/weights/depth.safetensors
echo "shipped: depthsvc/weights/depth.safetensors (tables: docs/depth/depth_eval.md)"
