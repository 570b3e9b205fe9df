#!/usr/bin/env bash
# FRAPPE++ full model vs the w/o-pressure ablation on pmx-synthetic data with occlusion and camera
# drift; writes experiments/results/frappe_ablation/{table.md,metrics.json}.
#
#   experiments/frappe_ablation.sh [DATA_ROOT] [MINUTES_PER_RUN]
#
# Data: 4 subjects (1.58-1.86 m) x 9 simple motions x 90 frames at 30 Hz, 30% of frames occluded,
# camera height drifting 0.3 m per clip; validation and the table = the last subject (unseen body).
# Budget: both models get MINUTES_PER_RUN of wall clock (the w/o-pressure model is far cheaper per
# step, so it runs many more epochs), and the w/o-pressure model is also trained for exactly as many
# epochs as the full model completed (same number of optimisation steps).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
DATA=${1:-data/synth_ablation}
MIN=${2:-5}
OUT=runs/frappe_ablation
RES=experiments/results/frappe_ablation
mkdir -p "$OUT" "$RES"
export MUJOCO_GL=${MUJOCO_GL:-egl}
if [ ! -d "$DATA" ]; then
  heights=(1.58 1.66 1.74 1.86)
  motions=(stand squat hop weight_shift walk_in_place single_leg_balance step_forward step_turn arm_raise)
  for i in 0 1 2 3; do
    for j in "${!motions[@]}"; do
      $PY -m pmx.data synth --motion "${motions[$j]}" --out "$DATA/20260101/S0$((i+1))/${motions[$j]}" \
        --height "${heights[$i]}" --seed $((10*i+j)) --frames 90 --occlusion 0.3 --camera-drift 0.3 >/dev/null
    done
    echo "subject S0$((i+1)) synthesised"
  done
fi
for ab in full no_pressure; do
  $PY -m pmx.estimator train --data "$DATA" --out "$OUT/$ab" --config cpu --ablation "$ab" \
      --epochs 200 --max-minutes "$MIN" --seed 0
  $PY -m pmx.estimator infer --ckpt "$OUT/$ab" --seq "$DATA/20260101/S04" --out "$OUT/$ab/pred/20260101/S04"
done
EPOCHS=$(ls "$OUT/full/checkpoints" | sort -n | tail -1)
$PY -m pmx.estimator train --data "$DATA" --out "$OUT/no_pressure_same_steps" --config cpu --ablation no_pressure \
    --epochs "$EPOCHS" --seed 0
$PY -m pmx.estimator infer --ckpt "$OUT/no_pressure_same_steps" --seq "$DATA/20260101/S04" \
    --out "$OUT/no_pressure_same_steps/pred/20260101/S04"
$PY -m pmx.eval.mocap mocap \
    --pred "$OUT/full/pred" --label "Full Model ($EPOCHS epochs, ${MIN} min)" \
    --pred "$OUT/no_pressure_same_steps/pred" --label "w/o Pressure ($EPOCHS epochs)" \
    --pred "$OUT/no_pressure/pred" --label "w/o Pressure (${MIN} min)" \
    --gt "$DATA" --table all --json "$RES/metrics.json" | tee "$RES/table.md"
