"""Size of the portable training state (pmx.rl.portable) of a PSP run on the 48 G1 Moves CSV clips at
4096 worlds: shapes from the real trainer (eval_shape, nothing compiled), network and optimiser leaves
random normal (incompressible: an upper bound), o_ref / o_human the library's own. Run from the repo root:
PYTHONPATH=$PWD python experiments/results/portable_state_size/measure.py [MOTION [NUM_ENVS [INPUT_FPS]]]
(default: the G1 Moves CSVs, 4096 worlds, 60 fps; INPUT_FPS "-" for npz motions)."""
import sys
import time
import jax
import numpy as np
from pmx.train_policy import parse_args, build, run_config
from pmx.rl.train import Trainer
from pmx.rl import portable
from pmx.run.checkpoint import Checkpointer
motion, envs, fps = (sys.argv[1:] + ["../shared/data/g1_moves/**/*.csv", "4096", "60"][len(sys.argv) - 1:])[:3]
args = parse_args(["--motion", motion, *(["--input-fps", fps] if fps != "-" else []),
                   "--out", "/tmp/pmx_portable_size_run", "--num-envs", envs])
library, src, env, ppo, ccfg = build(args)
tr = Trainer(env, ppo, ccfg)
shapes = jax.eval_shape(tr.init)
rng = np.random.default_rng(0)
o_h = np.asarray(env.initial_params().o_ref)
def fill(path, s):
    k = jax.tree_util.keystr(path)
    if k in (".curriculum.o_ref", ".curriculum.o_human"):
        return o_h if k.endswith("human") else o_h + 0.01 * rng.standard_normal(o_h.shape).astype(np.float32)
    if not portable.is_portable(k):
        return np.zeros(s.shape, s.dtype)
    if np.issubdtype(s.dtype, np.floating):
        return rng.standard_normal(s.shape).astype(s.dtype)
    return np.zeros(s.shape, s.dtype)
ts = jax.tree_util.tree_map_with_path(fill, shapes)
full = sum(np.asarray(v).nbytes for v in Checkpointer._flat(ts).values())
arr = portable.portable_arrays(ts)
raw = sum(v.nbytes for v in arr.values())
cfg = run_config(args, src, env, ppo, ccfg)
t = time.perf_counter(); p = portable.save("/tmp/pmx_portable_psp48.npz", ts, cfg); dt = time.perf_counter() - t
print(f"full TrainingState {full/2**20:.1f} MiB; portable leaves {raw/2**20:.2f} MiB raw, file {portable.size_note(p)}, written in {dt:.2f} s")
big = sorted(((v.nbytes, k, v.shape) for k, v in arr.items()), reverse=True)[:8]
for b, k, s in big: print(f"  {b/2**20:7.2f} MiB {k} {s}")
print("o_ref (C,T):", o_h.shape, "params:", sum(np.size(x) for x in jax.tree_util.tree_leaves(ts.params)))
