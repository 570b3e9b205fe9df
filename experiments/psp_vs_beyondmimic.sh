#!/usr/bin/env bash
# The paper's control comparison on one motion: train BeyondMimic (pressure weight 0) and PSP with
# everything else equal, then evaluate both in CPU MuJoCo with the same trials.
#   experiments/psp_vs_beyondmimic.sh MOTION [ITERATIONS] [NUM_ENVS] [OUT_DIR]
# e.g. experiments/psp_vs_beyondmimic.sh clip.npz 2000 4096 runs/clip   (GPU-sized)
#      experiments/psp_vs_beyondmimic.sh clip.npz 20 64 runs/clip_cpu   (CPU smoke run)
# Re-running continues both trainings from their checkpoints. Results: RUN/eval/<label>.json and
# $OUT_DIR/table.txt, learning curves $OUT_DIR/curves.png (REFERENCE_LABEL names the reference source in the table).
set -euo pipefail
motion=${1:?motion file (.npz, or .csv with INPUT_FPS set)}
iters=${2:-2000}; envs=${3:-4096}; out=${4:-runs/$(basename "${motion%.*}")}
py=${PYTHON:-python}
input=(); [ -n "${INPUT_FPS:-}" ] && input=(--input-fps "$INPUT_FPS")
for policy in beyondmimic psp; do
  run="$out/$policy"
  resume=()
  if compgen -G "$run/checkpoints/*" > /dev/null; then resume=(--resume)
  else rm -rf "$run"; fi   # a run stopped before its first checkpoint starts again
  "$py" -m pmx.train_policy --motion "$motion" "${input[@]}" --policy "$policy" --num-envs "$envs" \
    --iterations "$iters" --out "$run" "${resume[@]}"
done
for policy in beyondmimic psp; do
  JAX_PLATFORMS=cpu "$py" -m pmx.eval policy --run "$out/$policy" --motion "$motion" "${input[@]}" \
    --trials 20 --seed 0 --reference-label "${REFERENCE_LABEL:-$(basename "${motion%.*}")}" --quiet
done
"$py" -m pmx.eval table --runs "$out/beyondmimic" "$out/psp" | tee "$out/table.txt"
"$py" -m pmx.rl.compare "$out/psp" "$out/beyondmimic" --labels PSP BeyondMimic --out "$out/curves.png"
