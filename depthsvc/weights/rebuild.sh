#!/bin/sh
# Rebuild the shipped depth checkpoint from nothing: one command, `sh depthsvc/weights/rebuild.sh`.
# 1. Renders the data set, trains the weighted (eq. 3.20) and the equal-weight model side by side
#    on the same data and seed (one torch thread each) and evaluates both on the held-out test
#    split into docs/depth/ (the ablation). Schedule: 2000 steps (2e-4 until step 1666, then
#    1e-4), resumed to 2400 (1e-4).
# 2. Fine-tunes the weighted model on close-approach flights (docs/DEPTH.md, "Near range"),
#    in the four stages it was trained in (each stage's --steps sets its learning-rate switch),
#    evaluates it beside the 2400-step model into docs/depth/finetune/, and ships it.
# 3. Fine-tunes that model on thin poles, oblique walls and boxes in rounds; ships it beside (below).
# 4. Learns the pose instead of taking it from odometry (issue 22 part 1, docs/DEPTH.md "The
#    searched pose") on flights rendered 0.1 s apart, beside the odometry control; ships both.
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

# 3. Thin and near things (issue 22): the shipped model fine-tuned 6000 steps on close-approach
#    flights with 20 scene-thin layouts added, then that model 6000 steps more (a fresh Adam and
#    schedule), scored beside it on the test split with 5 thin layouts added (error by obstacle
#    width, thin-pole recall) into docs/depth/thin/; shipped beside the default as
#    depth-thin.safetensors (`oda depthsvc --checkpoint ...`).
$ODA depth dataset --out data/depth-thin --thin-train 20 --thin-val 1 --thin-test 5
$ODA depth dataset --out data/depth-thin-close --look-ahead 0.6 --turn-within 0.3 --min-clearance 0.4 \
    --thin-train 20 --thin-val 1 --thin-test 5
for steps in 1500 3000 6000; do
    $ODA depth train --data data/depth-thin-close --out runs/depth/thin --init depthsvc/weights/depth.safetensors --steps "$steps"
    cp runs/depth/thin/depth.safetensors "runs/depth/thin/depth-s$steps.safetensors"
done
for steps in 3000 6000; do
    $ODA depth train --data data/depth-thin-close --out runs/depth/thin-more --init runs/depth/thin/depth-s6000.safetensors --steps "$steps"
    cp runs/depth/thin-more/depth.safetensors "runs/depth/thin-more/depth-s$steps.safetensors"
done
$ODA depth eval shipped=depthsvc/weights/depth.safetensors thin3000=runs/depth/thin/depth-s3000.safetensors \
    thin6000=runs/depth/thin/depth-s6000.safetensors --data data/depth-thin --out docs/depth/thin
$ODA depth eval thin6000=runs/depth/thin/depth-s6000.safetensors thin6000+3000=runs/depth/thin-more/depth-s3000.safetensors \
    thin6000+6000=runs/depth/thin-more/depth-s6000.safetensors --data data/depth-thin --out docs/depth/thin-more
# then 3000 steps more on the same data, and from there 3000 steps on the same kind of flights
# rendered 0.25 s apart with references at 0.25, 0.5 and 1 s (--strides 1,2,4): the third
# round, scored beside the two before it into runs/depth/thin-round3-eval/ (docs/depth/thin-round3/
# holds these and the round's other four fine-tunes; its val/ chose this one); shipped
$ODA depth train --data data/depth-thin-close --out runs/depth/thin-half3k --init runs/depth/thin-more/depth-s6000.safetensors --steps 3000
$ODA depth dataset --out data/depth-thin-close-dt025 --look-ahead 0.6 --turn-within 0.3 --min-clearance 0.4 \
    --thin-train 20 --thin-val 1 --thin-test 5 --dt 0.25 --frames 80
$ODA depth train --data data/depth-thin-close-dt025 --out runs/depth/thin-strides124 \
    --init runs/depth/thin-half3k/depth.safetensors --strides 1,2,4 --steps 3000
for split in test val; do
    out=runs/depth/thin-round3-eval/$split
    $ODA depth eval thin12000=runs/depth/thin-more/depth-s6000.safetensors thin+3000=runs/depth/thin-half3k/depth.safetensors \
        strides124+3000=runs/depth/thin-strides124/depth.safetensors --data data/depth-thin --split "$split" --out "$out"
done
cp runs/depth/thin-more/depth-s6000.safetensors depthsvc/weights/depth-thin-s12000.safetensors  # the second round's, flown held out
cp runs/depth/thin-strides124/depth.safetensors depthsvc/weights/depth-thin-round3.safetensors  # the third round's, flown held out
# the fifth round (docs/DEPTH.md): the third round's model 3000 steps twice more on the same data,
# then 3000 steps each on close flights in 80, 160 and 320 texture banks (each set has a bank per
# scene, and the last two twice and four times the flights); scored beside the third round's on
# the validation split with six thin layouts (which chose it) and on the test split; shipped
$ODA depth train --data data/depth-thin-close-dt025 --out runs/depth/thin-s124more \
    --init runs/depth/thin-strides124/depth.safetensors --strides 1,2,4 --steps 3000
$ODA depth train --data data/depth-thin-close-dt025 --out runs/depth/thin-s124x3 \
    --init runs/depth/thin-s124more/depth.safetensors --strides 1,2,4 --steps 3000
init=runs/depth/thin-s124x3/depth.safetensors
for banks in 80 160 320; do
    $ODA depth dataset --out "data/depth-thin-close-dt025-tex$banks" --train-scenes $((banks * 3 / 4)) \
        --thin-train $((banks / 4)) --texture-banks "$banks" --look-ahead 0.6 --turn-within 0.3 \
        --min-clearance 0.4 --thin-val 1 --thin-test 5 --dt 0.25 --frames 80
    $ODA depth train --data "data/depth-thin-close-dt025-tex$banks" --out "runs/depth/thin-tex$banks" \
        --init "$init" --strides 1,2,4 --steps 3000
    init="runs/depth/thin-tex$banks/depth.safetensors"
done
$ODA depth dataset --out data/depth-thin --thin-train 20 --thin-val 6 --thin-test 5  # five more val layouts
for split in test val; do
    out=runs/depth/thin-round5-eval/$split
    $ODA depth eval round3=runs/depth/thin-strides124/depth.safetensors tex320=runs/depth/thin-tex320/depth.safetensors \
        --data data/depth-thin --split "$split" --out "$out"
done
cp runs/depth/thin-tex320/depth.safetensors depthsvc/weights/depth-thin-round5.safetensors  # the fifth round's, flown held out
# the sixth, seventh and eighth rounds: from the fifth round's model, 3000 steps at a time on
# close flights in 640 banks (twice) and 960 banks (five times), scored on both splits; the
# validation split chose the 640-bank model's second run in the seventh (RESULTS.md, base
# 3.66e9; kept as depth-thin-round7) and the 960-bank model's second run in the eighth
# (base 3.67e9; kept as depth-thin-round8)
for banks in 640 960; do
    $ODA depth dataset --out "data/depth-thin-close-dt025-tex$banks" --train-scenes $((banks * 3 / 4)) \
        --thin-train $((banks / 4)) --texture-banks "$banks" --look-ahead 0.6 --turn-within 0.3 \
        --min-clearance 0.4 --thin-val 1 --thin-test 5 --dt 0.25 --frames 80
    init=runs/depth/thin-tex320/depth.safetensors
    for run in "" x2 x3 x4 x5; do
        if [ "$banks$run" = 640x3 ]; then break; fi  # 640 banks: two runs
        $ODA depth train --data "data/depth-thin-close-dt025-tex$banks" --out "runs/depth/thin-tex$banks$run" \
            --init "$init" --strides 1,2,4 --steps 3000
        init="runs/depth/thin-tex$banks$run/depth.safetensors"
    done
done
for split in test val; do
    out=runs/depth/thin-round7-eval/$split
    $ODA depth eval shipped=runs/depth/thin-tex320/depth.safetensors tex640=runs/depth/thin-tex640/depth.safetensors \
        tex640x2=runs/depth/thin-tex640x2/depth.safetensors tex960=runs/depth/thin-tex960/depth.safetensors \
        tex960x2=runs/depth/thin-tex960x2/depth.safetensors tex960x3=runs/depth/thin-tex960x3/depth.safetensors \
        --data data/depth-thin --split "$split" --out "$out"
done
cp runs/depth/thin-tex640x2/depth.safetensors depthsvc/weights/depth-thin-round7.safetensors  # the seventh round's, flown held out
for split in test val; do
    out=runs/depth/thin-round8-eval/$split
    $ODA depth eval round7=runs/depth/thin-tex640x2/depth.safetensors tex960x2=runs/depth/thin-tex960x2/depth.safetensors \
        tex960x3=runs/depth/thin-tex960x3/depth.safetensors tex960x4=runs/depth/thin-tex960x4/depth.safetensors \
        tex960x5=runs/depth/thin-tex960x5/depth.safetensors --data data/depth-thin --split "$split" --out "$out"
done
cp runs/depth/thin-tex960x2/depth.safetensors depthsvc/weights/depth-thin-round8.safetensors  # the eighth round's, flown held out
# the ninth round: from the eighth round's model, twice the close flights in the same 960 banks
# (the 720 + 240 of before and as many new layouts), 3000 steps twice; the validation split
# chose (RESULTS.md, base 3.68e9) the second run; shipped
$ODA depth dataset --out data/depth-thin-close-dt025-tex960w --train-scenes 1440 --thin-train 480 \
    --texture-banks 960 --look-ahead 0.6 --turn-within 0.3 --min-clearance 0.4 --thin-val 1 --thin-test 5 \
    --dt 0.25 --frames 80
init=runs/depth/thin-tex960x2/depth.safetensors
for run in "" x2; do
    $ODA depth train --data data/depth-thin-close-dt025-tex960w --out "runs/depth/thin-tex960w$run" \
        --init "$init" --strides 1,2,4 --steps 3000
    init="runs/depth/thin-tex960w$run/depth.safetensors"
done
for split in test val; do
    out=runs/depth/thin-round9-eval/$split
    $ODA depth eval round8=runs/depth/thin-tex960x2/depth.safetensors tex960w=runs/depth/thin-tex960w/depth.safetensors \
        tex960wx2=runs/depth/thin-tex960wx2/depth.safetensors --data data/depth-thin --split "$split" --out "$out"
done
cp runs/depth/thin-tex960wx2/depth.safetensors depthsvc/weights/depth-thin-round9.safetensors  # the ninth round's, flown held out
# the tenth and eleventh rounds: the loss changed, not the data (docs/DEPTH.md "The tenth
# round"). From the ninth round's model on its data, 3000 steps each: the finest scale scored
# at the frame's size, the target seen through a window, both, and the first run on. The
# tenth round's rule kept the ninth round's model (RESULTS.md, base 3.69e9); the eleventh's
# (base 3.61e9) chose the finest-frame run, flown held out and kept as depth-thin-round11
close=data/depth-thin-close-dt025-tex960w
round9=runs/depth/thin-tex960wx2/depth.safetensors
$ODA depth train --data $close --out runs/depth/thin-finest --init $round9 --strides 1,2,4 --steps 3000 --loss-res finest-frame
$ODA depth train --data $close --out runs/depth/thin-crop --init $round9 --strides 1,2,4 --steps 3000 --target-crop 32
$ODA depth train --data $close --out runs/depth/thin-crop-finest --init $round9 --strides 1,2,4 --steps 3000 \
    --target-crop 32 --loss-res finest-frame
$ODA depth train --data $close --out runs/depth/thin-finest-x2 --init runs/depth/thin-finest/depth.safetensors \
    --strides 1,2,4 --steps 3000 --loss-res finest-frame
for split in test val; do
    $ODA depth eval round9=$round9 finest=runs/depth/thin-finest/depth.safetensors crop=runs/depth/thin-crop/depth.safetensors \
        crop-finest=runs/depth/thin-crop-finest/depth.safetensors --data data/depth-thin --split "$split" \
        --out "runs/depth/thin-round10-eval/$split"
    $ODA depth eval round9=$round9 finest=runs/depth/thin-finest/depth.safetensors \
        crop-finest=runs/depth/thin-crop-finest/depth.safetensors finest-x2=runs/depth/thin-finest-x2/depth.safetensors \
        --data data/depth-thin --split "$split" --out "runs/depth/thin-round11-eval/$split"
done
cp runs/depth/thin-finest/depth.safetensors depthsvc/weights/depth-thin-round11.safetensors  # the eleventh round's, flown held out
# the twelfth round: from the eleventh round's model, 3000 steps with the loss at each scale's
# own size again, and the same with the window; the rule (RESULTS.md, base 3.62e9, gating on
# the near poles) chose the first; shipped
finest=runs/depth/thin-finest/depth.safetensors
$ODA depth train --data $close --out runs/depth/thin-finest-scale --init $finest --strides 1,2,4 --steps 3000
$ODA depth train --data $close --out runs/depth/thin-finest-scale-crop --init $finest --strides 1,2,4 --steps 3000 \
    --target-crop 32
for split in test val; do
    $ODA depth eval round9=$round9 finest=$finest finest-scale=runs/depth/thin-finest-scale/depth.safetensors \
        finest-scale-crop=runs/depth/thin-finest-scale-crop/depth.safetensors --data data/depth-thin --split "$split" \
        --out "runs/depth/thin-round12-eval/$split"
done
cp runs/depth/thin-finest-scale/depth.safetensors depthsvc/weights/depth-thin.safetensors
# 4. Learnt pose: a first stage at the known speed (no turn, |t| straight ahead), then from it
# the pose net with each reference's yaw and direction searched on the warp's error, with and
# without the teaching term, and the odometry's pose as the control; the same data, seed and
# schedule. The validation split chose the run without the teaching term (RESULTS.md); shipped
# beside the default with its pose net and the control
$ODA depth dataset --out data/depth-dt01 --dt 0.1 --frames 200
straight=runs/depth/straight-dt01/depth.safetensors
$ODA depth train --data data/depth-dt01 --out runs/depth/straight-dt01 --pose straight --strides 1,2,4 --steps 2400
for steps in 2400 4800; do
    $ODA depth train --data data/depth-dt01 --out runs/depth/odo-strides-from-straight --init $straight \
        --strides 1,2,4 --steps $steps
    for teach in 0 10; do
        $ODA depth train --data data/depth-dt01 --out runs/depth/search-t$teach-from-straight --init $straight \
            --pose net-planar --pose-width 1 --strides 1,2,4 --pose-search turn-direction --search-teach $teach \
            --steps $steps
    done
    for run in odo-strides search-t0 search-t10; do
        cp runs/depth/$run-from-straight/depth.safetensors runs/depth/$run-from-straight/depth-s$steps.safetensors
    done
    for run in search-t0 search-t10; do
        cp runs/depth/$run-from-straight/pose.safetensors runs/depth/$run-from-straight/pose-s$steps.safetensors
    done
done
for split in test val; do
    $ODA depth eval odo-strides2400=runs/depth/odo-strides-from-straight/depth-s2400.safetensors \
        search-t0-2400=runs/depth/search-t0-from-straight/depth-s2400.safetensors \
        search-t10-2400=runs/depth/search-t10-from-straight/depth-s2400.safetensors \
        odo-strides4800=runs/depth/odo-strides-from-straight/depth-s4800.safetensors \
        search-t0-4800=runs/depth/search-t0-from-straight/depth-s4800.safetensors \
        search-t10-4800=runs/depth/search-t10-from-straight/depth-s4800.safetensors \
        --data data/depth-dt01 --split "$split" --out "runs/depth/pose-search-eval/$split"
done
# the round's model (search-t0, by validation at 2400 steps) ships at 4800 steps, its lower
# validation Abs Rel (0.102 against 0.114)
cp runs/depth/search-t0-from-straight/depth-s4800.safetensors depthsvc/weights/depth-searched-pose.safetensors
cp runs/depth/search-t0-from-straight/pose-s4800.safetensors depthsvc/weights/pose-searched.safetensors
cp runs/depth/odo-strides-from-straight/depth-s4800.safetensors depthsvc/weights/depth-dt01-odometry.safetensors
echo "shipped: depthsvc/weights/depth.safetensors and depth-thin.safetensors (tables: docs/depth/depth_eval.md, docs/depth/finetune/, docs/depth/thin/, docs/depth/thin-round3/, docs/depth/thin-round5/, docs/depth/thin-round7/, docs/depth/thin-round8/, docs/depth/thin-round9/, docs/depth/thin-round10/, docs/depth/thin-round11/, docs/depth/thin-round12/), and the learnt-pose pair depth-searched-pose.safetensors + pose-searched.safetensors beside depth-dt01-odometry.safetensors (docs/depth/pose-search/)"
