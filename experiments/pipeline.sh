#!/usr/bin/env bash
# The whole PressMimic pipeline with pmx's own commands, on pmx's synthetic MotionPRO-style data:
#   synthetic RGB + pressure --(FRAPPE++ train/infer)--> human motion --(placo retarget)--> G1 motion
#   --(PSP and BeyondMimic training in MJX)--> policies --(CPU MuJoCo evaluation)--> the paper's table
# with two references for each motion (the synthetic ground truth, "Optical MoCap"'s stand-in, and the
# FRAPPE++ estimate) and two control policies (BeyondMimic, PSP).
#   experiments/pipeline.sh [OUT_DIR] [MOTION] [ITERATIONS] [NUM_ENVS] [ESTIMATOR_EPOCHS]
# MOTION is a motion of the held-out test subject (S04 of the bundled dataset: 4 subjects x 9 motions,
# each motion also performed by the three training subjects), or "auto" for its first one.
# e.g. experiments/pipeline.sh runs/pipeline_cpu auto 20 64 16             (CPU smoke run, ~30 min)
#      experiments/pipeline.sh runs/pipeline step_forward 2000 4096 40     (GPU-sized)
# The estimator trains a fixed number of epochs (its cosine schedule is set by the count, not the clock).
# Every step is skipped when its output exists, so a re-run continues where it stopped.
# SMPL_MODEL=path/SMPL_NEUTRAL.pkl (optional) gives the mocap table its PVE column (--body-model).
set -euo pipefail
out=${1:-runs/pipeline_cpu}; motion=${2:-auto}; iters=${3:-20}; envs=${4:-64}; est_epochs=${5:-16}
py=${PYTHON:-python}
step() { echo; echo "== $*"; }
mkdir -p "$out"

step "1. synthetic MotionPRO-style data (occlusion 0.3, camera drift 0.3 m) -> $out/data"
[ -f "$out/data/.pmx-complete" ] || { rm -rf "$out/data";
  "$py" -m pmx.data synth --default --out "$out/data" --occlusion 0.3 --camera-drift 0.3 && touch "$out/data/.pmx-complete"; }

step "2. FRAPPE++ training (CPU preset, ${est_epochs} epochs) -> $out/estimator"
resume=()
if compgen -G "$out/estimator/checkpoints/*" > /dev/null; then resume=(--resume)
else rm -rf "$out/estimator"; fi   # a run stopped before its first checkpoint starts again
"$py" -m pmx.estimator train --data "$out/data" --out "$out/estimator" --config cpu --epochs "$est_epochs" \
  "${resume[@]}"

# The held-out (test) subject's sequence of this motion (split.json is written by the trainer).
seq=$("$py" - "$out" "$motion" <<'PY'
import json, sys
from pathlib import Path
out, motion = Path(sys.argv[1]), sys.argv[2]
test = json.loads((out / "estimator" / "split.json").read_text())["test"]
hits = test[:1] if motion == "auto" else [s for s in test if s.endswith("/" + motion)]
if not hits:
    sys.exit(f"error: no test sequence of motion {motion!r} in {out}/estimator/split.json "
             f"(held-out sequences: {test})")
print(out / "data" / hits[0])
PY
)
motion=$(basename "$seq")
step "3. FRAPPE++ inference on the held-out $seq"
mkdir -p "$out/human" "$out/motions"
[ -f "$out/human/frappe_$motion.npz" ] || "$py" -m pmx.estimator infer --ckpt "$out/estimator" --seq "$seq" \
  --out "$out/human/frappe_$motion.npz"
"$py" -m pmx.eval mocap --pred "$out/human/frappe_$motion.npz" --label "FRAPPE++" --gt "$seq" \
  --json "$out/human/mocap_$motion.json" ${SMPL_MODEL:+--body-model "$SMPL_MODEL"}

step "4. retargeting both references to the G1"
[ -f "$out/motions/gt_$motion.npz" ] || "$py" -m pmx.retarget "$seq" --format motionpro \
  --out "$out/motions/gt_$motion.npz" --plot "$out/motions/gt_$motion.png"
[ -f "$out/motions/frappe_$motion.npz" ] || "$py" -m pmx.retarget "$out/human/frappe_$motion.npz" \
  --out "$out/motions/frappe_$motion.npz" --plot "$out/motions/frappe_$motion.png"

step "5. BeyondMimic and PSP on each reference (${iters} iterations x ${envs} envs)"
for ref in gt frappe; do
  for policy in beyondmimic psp; do
    run="$out/policies/${ref}_$policy"
    resume=(); [ -f "$run/config.json" ] && resume=(--resume)
    "$py" -m pmx.train_policy --motion "$out/motions/${ref}_$motion.npz" --policy "$policy" \
      --num-envs "$envs" --iterations "$iters" --checkpoint-every 10 --out "$run" "${resume[@]}"
  done
done

step "6. evaluation in CPU MuJoCo (20 seeded trials each) and the paper's table"
for ref in gt frappe; do
  label=$([ "$ref" = gt ] && echo "Synthetic GT (optical mocap stand-in)" || echo "FRAPPE++ (ours)")
  for policy in beyondmimic psp; do
    run="$out/policies/${ref}_$policy"
    JAX_PLATFORMS=cpu "$py" -m pmx.eval policy --run "$run" --motion "$out/motions/${ref}_$motion.npz" \
      --trials 20 --seed 0 --reference-label "$label" --quiet
  done
done
"$py" -m pmx.eval table --runs "$out"/policies/* | tee "$out/table.txt"
"$py" -m pmx.eval table --runs "$out"/policies/* --format markdown > "$out/table.md"
echo "video of one trial: $py -m pmx.eval policy --run $out/policies/frappe_psp --motion $out/motions/frappe_$motion.npz --trials 1 --video $out/frappe_psp.mp4"
