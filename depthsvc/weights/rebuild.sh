#!/bin/sh
# Rebuild the shipped depth checkpoint from nothing: one command, `sh depthsvc/weights/rebuild.sh`.
# Renders the data set, trains the weighted (eq. 3.20) and the equal-weight model side by side
# on the same data and seed (one torch thread each), evaluates both on the held-out test split
# into docs/depth/, and ships the weighted model. Every step is resumable: rerun after a stop.
# STEPS=N overrides the number of optimiser steps (default: that of the shipped model).
set -e
cd "$(dirname "$0")/../.."
ODA=${ODA:-.venv/bin/oda}
STEPS=${STEPS:-2000}
$ODA depth dataset --out data/depth
mkdir -p runs/depth
$ODA depth train --data data/depth --out runs/depth/weighted --weights weighted --steps "$STEPS" \
    > runs/depth/weighted.log 2>&1 &
WEIGHTED=$!
$ODA depth train --data data/depth --out runs/depth/equal --weights equal --steps "$STEPS"
wait "$WEIGHTED" || { echo "weighted run failed: see runs/depth/weighted.log"; exit 1; }
$ODA depth eval weighted=runs/depth/weighted/depth.safetensors equal=runs/depth/equal/depth.safetensors \
    --data data/depth --out docs/depth
cp runs/depth/weighted/depth.safetensors depthsvc/weights/depth.safetensors
echo "shipped: depthsvc/weights/depth.safetensors (tables: docs/depth/depth_eval.md)"
