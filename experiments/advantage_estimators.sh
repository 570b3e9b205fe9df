#!/usr/bin/env bash
# BeyondMimic and PSP under each PPO update (--advantage gae: rsl_rl's, the default since issue 36;
# --advantage brax: Brax's compute_ppo_loss, pmx before it), several seeds, one run at a time.
#   experiments/advantage_estimators.sh MOTION ITERATIONS NUM_ENVS OUT_DIR [SEEDS...]
# e.g. INPUT_FPS=60 experiments/advantage_estimators.sh tests/data/B_HandsUp.csv 50 64 runs/adv_cpu 0 1
# A finished run (its policy bundle written) is skipped, so re-running completes the set. Summary and
# plot: python -m experiments.advantage_estimators OUT_DIR --out RESULTS_DIR.
set -euo pipefail
motion=${1:?motion file}; iters=${2:?iterations}; envs=${3:?num envs}; out=${4:?out dir}; shift 4
seeds=("${@:-0 1}"); [ $# -eq 0 ] && seeds=(0 1)
py=${PYTHON:-python}
input=(); [ -n "${INPUT_FPS:-}" ] && input=(--input-fps "$INPUT_FPS")
for policy in beyondmimic psp; do
  for adv in gae brax; do
    for seed in "${seeds[@]}"; do
      run="$out/${policy}_${adv}_s${seed}"
      [ -f "$run/policy/policy.json" ] && continue
      rm -rf "$run"
      "$py" -m pmx.train_policy --motion "$motion" "${input[@]}" --policy "$policy" --advantage "$adv" \
        --seed "$seed" --num-envs "$envs" --iterations "$iters" --checkpoint-every "$iters" --out "$run"
    done
  done
done
