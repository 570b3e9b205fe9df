"""FRAPPE++ inference throughput (frames/s) of the encode-once predictor, compile time excluded;
and, with ``--train-step``, the time of one training step (batch assembly + jitted step, ms); with
``--memory``, the memory XLA's compiled training step asks for (compiled, not run: works on the CPU
for the paper preset's 111 GB too).

    python -m bench.estimator_speed [--preset cpu paper] [--ablation full] [--frames 600] [--repeats 3]
    python -m bench.estimator_speed --train-step --preset cpu --ablation full no_pressure [--batch-size 16]
    python -m bench.estimator_speed --memory --preset paper --spe-chunk 0 512   # XLA's memory of one step

Inputs are synthetic but shaped like MotionPRO: 2048-d image features and 160 x 120 mats with two
footprints (~200 active cells). Weights are random (speed does not depend on them). Reports the
device JAX runs on; run on the GPU machine for the GPU figure.
"""

from __future__ import annotations

import argparse
import platform
import time

import jax
import numpy as np

from pmx.estimator import data as D
from pmx.estimator.config import get_config
from pmx.estimator.infer import Predictor
from pmx.estimator.train import create_train_state


def synthetic_sequence(cfg, T: int, seed: int = 0) -> D.SequenceArrays:
    m = cfg.model
    rng = np.random.default_rng(seed)
    p = np.zeros((T, m.mat_rows, m.mat_cols), np.uint8)
    # two footprints of 20 x 8 cells on the 160 x 120 mat (~200 active cells), scaled to smaller mats
    fr, fc = max(1, min(20, m.mat_rows // 2)), max(1, min(8, m.mat_cols // 4))
    r0 = (m.mat_rows - fr) // 2
    for c0 in (m.mat_cols // 2 - fc - max(1, fc * 3 // 4), m.mat_cols // 2 + max(1, fc * 3 // 4)):
        p[:, r0:r0 + fr, c0:c0 + fc] = rng.integers(1, 255, (T, fr, fc)) * (rng.random((T, fr, fc)) < 0.6)
    return D.SequenceArrays(name="bench", subject="bench", fps=30.0,
                            image=rng.normal(size=(T, m.feature_dim)).astype(np.float32), pressure=p,
                            cam_axis=np.array([1.0, 0, 0], np.float32))


def measure(preset: str, ablation: str, frames: int, repeats: int, decode_batch: int, encode_chunk: int) -> dict:
    cfg = get_config(preset, ablation)
    _, state = create_train_state(cfg)
    seq = synthetic_sequence(cfg, frames)
    stats = {"feat_mean": np.zeros(cfg.model.feature_dim, np.float32), "feat_std": np.ones(cfg.model.feature_dim, np.float32),
             "transl_mean": np.zeros(3, np.float32), "transl_std": np.ones(3, np.float32),
             "height_mean": np.asarray(1.7, np.float32), "height_std": np.asarray(0.1, np.float32)}
    pr = Predictor(cfg=cfg, params=state.params, stats=stats, encode_chunk=encode_chunk, decode_batch=decode_batch)
    t0 = time.perf_counter()
    pr.predict(seq)                               # compile + first run
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = pr.predict(seq)
        jax.block_until_ready(out["joints"])
        times.append(time.perf_counter() - t0)
    best = min(times)
    n_params = sum(int(np.size(x)) for x in jax.tree_util.tree_leaves(state.params))
    return {"preset": preset, "ablation": ablation, "frames": frames, "params": n_params,
            "first_call_s": first, "best_s": best, "fps": frames / best}


def _train_setup(preset: str, ablation: str, batch_size: int | None, spe_chunk: int | None):
    """Config, a batch of ``batch_size`` windows of a 200-frame synthetic sequence with random targets,
    its stats, a fresh train state and the jitted step."""
    from pmx.estimator.train import make_train_step

    cfg = get_config(preset, ablation, **({} if spe_chunk is None else {"spe_chunk": spe_chunk}))
    B = batch_size or cfg.optim.batch_size
    T = 200
    rng = np.random.default_rng(0)
    seq = synthetic_sequence(cfg, T)
    seq.rotmats = np.tile(np.eye(3, dtype=np.float32), (T, 24, 1, 1))
    seq.betas = np.zeros((T, 10), np.float32)
    seq.height = np.full(T, 1.7, np.float32)
    seq.transl = rng.normal(size=(T, 3)).astype(np.float32)
    seq.joints = rng.normal(size=(T, 24, 3)).astype(np.float32)
    seq.contact = np.zeros((T, 24), bool)
    stats = D.compute_stats([seq])
    jstats = {k: jax.numpy.asarray(v) for k, v in stats.items()}
    win = D.make_windows([T], cfg.model.window, cfg.data.stride)
    take = np.arange(B) % len(win)
    _, state = create_train_state(cfg)
    return cfg, B, seq, win.take(take), stats, jstats, state, make_train_step(cfg)


def measure_train_memory(preset: str, ablation: str, batch_size: int | None = None,
                         spe_chunk: int | None = None) -> dict:
    """XLA's memory analysis of the compiled training step (nothing is run): temporary buffers, the
    arguments (state + batch) and the outputs, in bytes; what one step needs on top of what it is given."""
    cfg, B, seq, win, stats, jstats, state, step = _train_setup(preset, ablation, batch_size, spe_chunk)
    batch = D.make_batch([seq], win, stats, cfg.model)
    t0 = time.perf_counter()
    m = step.lower(state, batch, jstats).compile().memory_analysis()
    return {"batch": B, "spe_chunk": cfg.model.spe_chunk, "compile_s": time.perf_counter() - t0,
            "temp": m.temp_size_in_bytes, "args": m.argument_size_in_bytes, "out": m.output_size_in_bytes}


def measure_train_step(preset: str, ablation: str, repeats: int, batch_size: int | None = None,
                       spe_chunk: int | None = None) -> dict:
    """Median wall time of ``repeats`` training steps (batch assembly from the sequence + jitted step,
    compile excluded) on a 200-frame synthetic sequence with random targets."""
    cfg, B, seq, win, stats, jstats, state, step = _train_setup(preset, ablation, batch_size, spe_chunk)
    t0 = time.perf_counter()
    batch = D.make_batch([seq], win, stats, cfg.model)      # includes the one-off point selection
    state, m = step(state, batch, jstats)
    jax.block_until_ready(m["loss"])
    compile_s = time.perf_counter() - t0
    times, batch_times = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        batch = D.make_batch([seq], win, stats, cfg.model)
        t1 = time.perf_counter()
        state, m = step(state, batch, jstats)
        jax.block_until_ready(m["loss"])
        times.append(time.perf_counter() - t0)
        batch_times.append(t1 - t0)
    return {"batch": B, "spe_chunk": cfg.model.spe_chunk, "compile_s": compile_s,
            "batch_ms": 1e3 * float(np.median(batch_times)), "step_ms": 1e3 * float(np.median(times))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", nargs="+", default=["cpu", "paper"])
    ap.add_argument("--ablation", nargs="+", default=["full"])
    ap.add_argument("--train-step", action="store_true", help="time training steps instead of inference")
    ap.add_argument("--memory", action="store_true",
                    help="compile the training step and print XLA's memory analysis (runs nothing)")
    ap.add_argument("--batch-size", type=int, help="train-step batch (default: the preset's)")
    ap.add_argument("--spe-chunk", type=int, nargs="+", default=[None],
                    help="SPE frames per checkpointed pass, one row each (0: all at once; default: the preset's)")
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--decode-batch", type=int, default=8)
    ap.add_argument("--encode-chunk", type=int, default=64)
    args = ap.parse_args(argv)
    dev = jax.devices()[0]
    print(f"device: {dev.platform} {getattr(dev, 'device_kind', '')}; host {platform.processor() or platform.machine()}, "
          f"jax {jax.__version__}")
    rows = [(p, ab, c) for p in args.preset for ab in args.ablation for c in args.spe_chunk]
    if args.memory:
        print(f"{'preset':8s} {'ablation':12s} {'batch':>5s} {'spe_chunk':>9s} {'compile s':>10s} "
              f"{'temp GB':>8s} {'args GB':>8s} {'out GB':>7s}")
        for preset, ab, chunk in rows:
            r = measure_train_memory(preset, ab, args.batch_size, chunk)
            print(f"{preset:8s} {ab:12s} {r['batch']:5d} {r['spe_chunk']:9d} {r['compile_s']:10.1f} "
                  f"{r['temp'] / 1e9:8.2f} {r['args'] / 1e9:8.2f} {r['out'] / 1e9:7.2f}", flush=True)
        return 0
    if args.train_step:
        print(f"{'preset':8s} {'ablation':12s} {'batch':>5s} {'spe_chunk':>9s} {'compile s':>10s} {'batch ms':>9s} "
              f"{'step ms':>8s}")
        for preset, ab, chunk in rows:
            r = measure_train_step(preset, ab, max(args.repeats, 3), args.batch_size, chunk)
            print(f"{preset:8s} {ab:12s} {r['batch']:5d} {r['spe_chunk']:9d} {r['compile_s']:10.1f} "
                  f"{r['batch_ms']:9.1f} {r['step_ms']:8.0f}", flush=True)
        return 0
    print(f"{'preset':8s} {'ablation':12s} {'params':>11s} {'frames':>7s} {'first call s':>13s} {'frames/s':>9s}")
    for preset in args.preset:
        for ab in args.ablation:
            r = measure(preset, ab, args.frames, args.repeats, args.decode_batch, args.encode_chunk)
            print(f"{r['preset']:8s} {r['ablation']:12s} {r['params']:11,d} {r['frames']:7d} {r['first_call_s']:13.1f} "
                  f"{r['fps']:9.1f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
