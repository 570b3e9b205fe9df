"""Training of FRAPPE++: optax AdamW (warm-up, then a fixed hold-and-cosine schedule or reduce-on-plateau
with a floor), jitted step, orbax
checkpoints with exact resume, progress lines, ``metrics.jsonl``, TensorBoard events and, per epoch,
the motion-capture metrics of ``pmx.eval.mocap`` on two evaluation splits.

Splits (``RUN/split.json``, deterministic, from the sorted names only): ``test`` = every sequence of
the held-out subjects (``data.split_by_subject``, ``DataConfig.val_fraction``), what the tables
and the final ``done:`` line report (``test/...`` in ``metrics.jsonl``) and what never steers
training; ``val`` = ``DataConfig.train_val_fraction`` of each training subject's sequences
(``data.split_within_subjects``), logged per epoch (``val/...``) and, with ``schedule="plateau"``,
what drives the plateau rule; ``train`` = the rest. Without a ``val`` split (too few sequences per
subject) the plateau rule follows the epoch's mean training loss.

Run directory layout::

    RUN/config.json      the Config (preset, ablation, sizes, weights)
    RUN/stats.npz        normalisation statistics (training split)
    RUN/split.json       train / val / test sequence names, the test subjects and the rule
    RUN/checkpoints/<epoch>/   orbax checkpoint of the whole TrainState after that epoch
    RUN/metrics.jsonl    one JSON object per logged step ("kind": "train") and per epoch ("val")
    RUN/tb/              TensorBoard events (tensorboardX)

Resume: ``--resume`` restores the latest checkpoint (parameters, optimiser moments, step, plateau
state: lr scale, best validation loss, bad epochs); epoch e's shuffle depends only on (seed, e), so a
resumed run continues exactly as an uninterrupted one would. The split is recomputed and must equal
the run's ``split.json`` (a run written before the validation split existed, or other data, is
refused with a ``CheckpointError``).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import sys
import time
from pathlib import Path

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
import optax

from pmx.estimator import data as D
from pmx.estimator.config import Config
from pmx.estimator.losses import loss_terms, total_loss
from pmx.estimator.model import FrappePP
from pmx.eval import metrics as M
from pmx.eval.mocap import ALL_METRICS, aggregate_rows, format_cell, sequence_metrics, to_paper
from pmx.run.checkpoint import Checkpointer, CheckpointError
from pmx.run.logger import RunLogger
from pmx.run.stop import StopRequest, TrainingStopped


@flax.struct.dataclass
class TrainState:
    step: jax.Array
    epoch: jax.Array            # epochs completed
    params: dict
    opt_state: optax.OptState
    lr_scale: jax.Array         # reduce-on-plateau factor
    best_val: jax.Array
    bad_epochs: jax.Array


def make_optimizer(cfg: Config):
    o = cfg.optim
    return optax.chain(optax.clip_by_global_norm(o.grad_clip),
                       optax.inject_hyperparams(optax.adamw)(learning_rate=o.lr, weight_decay=o.weight_decay))


def _jnp_stats(stats: dict) -> dict:
    return {k: jnp.asarray(v) for k, v in stats.items()}


def example_inputs(cfg: Config, batch_size: int = 1):
    m = cfg.model
    C = m.context_frames
    img = (jnp.zeros((batch_size, C) + tuple(m.crop_size) + (3,)) if m.image_input == "crops"
           else jnp.zeros((batch_size, C, m.feature_dim)))
    pres = jnp.zeros((batch_size, C, m.mat_rows, m.mat_cols)) if m.uses_pressure else None
    return img, pres, jnp.ones((batch_size, C), bool)


@functools.lru_cache(maxsize=16)
def _jitted_init(m):
    """One compiled initialiser per model config (eager ``init`` dispatches every op separately)."""
    model = FrappePP(m)
    cfg = Config(model=m)
    return jax.jit(lambda key: model.init(key, *example_inputs(cfg)))


def create_train_state(cfg: Config, seed: int = 0) -> tuple[FrappePP, TrainState]:
    model = FrappePP(cfg.model)
    params = _jitted_init(cfg.model)(jax.random.PRNGKey(seed))
    opt = make_optimizer(cfg)
    state = TrainState(step=jnp.zeros((), jnp.int32), epoch=jnp.zeros((), jnp.int32), params=params,
                       opt_state=opt.init(params), lr_scale=jnp.ones((), jnp.float32),
                       best_val=jnp.asarray(jnp.inf, jnp.float32), bad_epochs=jnp.zeros((), jnp.int32))
    return model, state


@functools.lru_cache(maxsize=16)
def make_train_step(cfg: Config, body=None):
    """Jitted ``train_step(state, batch, stats) -> (state, metrics)`` (cached per config, so repeated
    runs in one process compile once)."""
    model = FrappePP(cfg.model)
    opt = make_optimizer(cfg)
    o = cfg.optim

    def loss_fn(params, batch, stats):
        theta = model.apply(params, batch["image"], batch.get("pressure"), batch["valid"])
        terms, _ = loss_terms(theta, batch, stats, body)
        return total_loss(terms, cfg.loss), terms

    @jax.jit
    def train_step(state: TrainState, batch, stats):
        (loss, terms), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.params, batch, stats)
        warm = jnp.minimum(1.0, (state.step + 1).astype(jnp.float32) / max(1, o.warmup_steps))
        lr = o.lr * warm * state.lr_scale
        opt_state = state.opt_state
        opt_state[1].hyperparams["learning_rate"] = lr
        updates, opt_state = opt.update(grads, opt_state, state.params)
        params = optax.apply_updates(state.params, updates)
        metrics = dict(terms, loss=loss, lr=lr, grad_norm=optax.tree.norm(grads))
        return state.replace(step=state.step + 1, params=params, opt_state=opt_state), metrics

    return train_step


def resume_config(saved: Config, given: Config, keep_optim: bool) -> Config:
    """The config a resume runs with: the run's ``saved`` one (model, loss, data, preset; the optimiser
    too unless ``keep_optim``, i.e. new epochs were asked for), except ``spe_chunk``, which is how a
    step runs, not what it computes: the ``given`` invocation's value holds."""
    return Config(model=dataclasses.replace(saved.model, spe_chunk=given.model.spe_chunk), loss=saved.loss,
                  optim=given.optim if keep_optim else saved.optim, data=saved.data, preset=saved.preset)


@functools.lru_cache(maxsize=16)
def make_eval_step(cfg: Config, body=None):
    """Jitted ``eval_step(params, batch, stats) -> (terms with loss, joints (B, L, 24, 3), theta)``."""
    model = FrappePP(cfg.model)

    @jax.jit
    def eval_step(params, batch, stats):
        theta = model.apply(params, batch["image"], batch.get("pressure"), batch["valid"])
        terms, pred = loss_terms(theta, batch, stats, body)
        return dict(terms, loss=total_loss(terms, cfg.loss)), pred["joints"], theta

    return eval_step


def plateau_update(state: TrainState, val_loss: float, cfg: Config) -> TrainState:
    """Reduce-on-plateau between epochs (host side): x ``plateau_factor`` after ``plateau_patience``
    epochs without a relative improvement of ``plateau_threshold`` on the best loss so far, never
    below ``min_lr_scale``: after k reductions the scale is max(min_lr_scale, plateau_factor^k).
    ``val_loss`` is the training subjects' validation loss (``train_and_evaluate``)."""
    o = cfg.optim
    best = float(state.best_val)
    if val_loss < best * (1.0 - o.plateau_threshold):
        return state.replace(best_val=jnp.asarray(val_loss, jnp.float32), bad_epochs=jnp.zeros((), jnp.int32))
    bad = int(state.bad_epochs) + 1
    scale = float(state.lr_scale)
    if bad >= o.plateau_patience:
        scale, bad = max(o.min_lr_scale, scale * o.plateau_factor), 0
    return state.replace(bad_epochs=jnp.asarray(bad, jnp.int32), lr_scale=jnp.asarray(scale, jnp.float32))


def cosine_scale(epoch: int, epochs: int, floor: float, start: float = 0.0) -> float:
    """The cosine schedule's scale of epoch ``epoch`` (0-based) of ``epochs``: 1 for the epochs before
    ``h = round(start (E - 1))``, then floor + (1 - floor) (1 + cos(pi (e - h) / (E - 1 - h))) / 2 down
    to ``floor`` at the last epoch (``E - 1``), ``floor`` from there on. ``start`` 0 is the plain
    cosine over the whole run."""
    last = max(epochs - 1, 1)
    hold = int(round(start * last))
    if epoch <= hold:
        return 1.0
    frac = min(1.0, (epoch - hold) / max(last - hold, 1))
    return float(floor + (1.0 - floor) * 0.5 * (1.0 + np.cos(np.pi * frac)))


def schedule_update(state: TrainState, epochs_done: int, signal: float, cfg: Config, epochs: int) -> TrainState:
    """The learning-rate scale for the next epoch, after ``epochs_done`` epochs: the cosine over the
    run's ``epochs`` after its hold (``OptimConfig.schedule = "cosine"``; ``signal`` is not read and the
    plateau state is left as it is), or the plateau rule on ``signal`` (``"plateau"``)."""
    o = cfg.optim
    if o.schedule == "cosine":
        return state.replace(lr_scale=jnp.asarray(cosine_scale(epochs_done, epochs, o.min_lr_scale, o.decay_start),
                                                  jnp.float32))
    return plateau_update(state, signal, cfg)


def validate(eval_step, params, seqs, stats, cfg: Config, prefix: str = "val") -> dict:
    """Loss over non-overlapping windows and the mocap metrics per sequence (frame-weighted, SI units),
    as ``{prefix}/<name>``."""

    m = cfg.model
    win = D.make_windows([s.num_frames for s in seqs], m.window, m.window)
    jstats = _jnp_stats(stats)
    preds = [np.zeros_like(s.joints) for s in seqs]
    sums, weight = {}, 0.0
    bs = cfg.optim.batch_size
    padded, n_real = D.pad_windows(win, bs)
    for b in range(len(padded) // bs):
        sub = padded.take(np.arange(b * bs, (b + 1) * bs))
        batch = D.make_batch(seqs, sub, stats, m)
        real = np.arange(b * bs, (b + 1) * bs) < n_real
        batch["frame_valid"] = batch["frame_valid"] * real[:, None]
        terms, joints, _ = eval_step(params, batch, jstats)
        w = float(batch["frame_valid"].sum())
        for k, v in terms.items():
            sums[k] = sums.get(k, 0.0) + float(v) * w
        weight += w
        joints = np.asarray(joints)
        for j in np.nonzero(real)[0]:
            s, st = int(sub.seq[j]), int(sub.start[j])
            n = min(m.window, seqs[s].num_frames - st)
            preds[s][st:st + n] = joints[j, :n]
    out = {f"{prefix}/{k}": v / max(weight, 1.0) for k, v in sums.items()}
    rows = [sequence_metrics(p, s.joints, s.contact, s.fps) for p, s in zip(preds, seqs)]
    out.update({f"{prefix}/{k}": v for k, v in aggregate_rows(rows, [s.num_frames for s in seqs]).items()})
    return out


SPLIT_RULE = ("test: every sequence of the last val_fraction of the sorted subject names (held out, reported, "
              "never steers training); val: train_val_fraction of each remaining subject's sequences by sorted "
              "name, rotating across subjects (steers the plateau rule); train: the rest")


def make_split(seqs: list, cfg: Config) -> dict:
    """The run's three splits as lists of sequences plus what ``split.json`` records."""
    rest, test = D.split_by_subject(seqs, cfg.data.val_fraction)
    train, val = D.split_within_subjects(rest, cfg.data.train_val_fraction)
    record = {"train": [s.name for s in train], "val": [s.name for s in val], "test": [s.name for s in test],
              "test_subjects": sorted({s.subject for s in test}),
              "test_frames": int(sum(s.num_frames for s in test)),
              "val_fraction": cfg.data.val_fraction, "train_val_fraction": cfg.data.train_val_fraction,
              "rule": SPLIT_RULE}
    return {"train": train, "val": val, "test": test, "record": record}


def check_split(saved: dict, record: dict, path: Path) -> None:
    """``CheckpointError`` unless a resumed run's saved split is the recomputed one."""
    if "test" not in saved:
        raise CheckpointError(f"{path}: written before pmx held out a validation split of the training subjects "
                              f"(its 'val' is the held-out subject, which used to steer the schedule); "
                              f"start a new run instead of --resume")
    for key in ("train", "val", "test"):
        if list(saved.get(key, [])) != record[key]:
            raise CheckpointError(f"{path}: the run's {key!r} split differs from the one this data gives "
                                  f"({len(saved.get(key, []))} vs {len(record[key])} sequences); resume on the "
                                  f"run's own data, or start a new run")


def summary_line(last: dict, split: dict, convention: str | None = None, schedule: str = "cosine") -> str:
    """The final line of a run: the held-out subject's mocap metrics in the tables' units
    (``pmx.eval.mocap.to_paper``, default the peers' convention) and the split they come from, then
    the schedule's validation loss and learning-rate scale."""

    convention = convention or M.DEFAULT_UNIT_CONVENTION
    parts = []
    test = {k[len("test/"):]: v for k, v in last.items() if k.startswith("test/")}
    if split.get("test") and not test:
        parts.append("no epoch was run (the run had already reached its epochs)")
    elif split.get("test"):
        pr = to_paper({k: v for k, v in test.items() if k in ALL_METRICS}, convention)
        cells = ", ".join(f"{k} {format_cell(pr[k])}" for k in ALL_METRICS if k in pr and np.isfinite(pr[k]))
        parts.append(f"test split = held-out subject {'+'.join(split.get('test_subjects', []))} "
                     f"({len(split['test'])} sequences, {split.get('test_frames', '?')} frames): {cells} "
                     f"({M.UNIT_LABELS[convention]}, others mm)")
    else:
        parts.append("no held-out test subject (the data has one subject)")
    if "epochs" in last:
        resumed = last["epochs"] - last.get("epochs_this_invocation", last["epochs"])
        parts.append(f"{last['epochs']} of {last.get('epochs_planned', last['epochs'])} epochs trained"
                     + (f" ({resumed} before this resume)" if resumed else ""))
    n_val = len(split.get("val", []))
    if "val/loss" in last:
        signal = f"val split of the training subjects ({n_val} sequences), loss {last['val/loss']:.4g}"
    elif "train/loss" in last:
        signal = f"training loss {last['train/loss']:.4g} (no val split)"
    else:
        signal = None
    sched = (f"cosine over the run's epochs ({signal})" if signal else "cosine") if schedule == "cosine" else signal
    if sched:
        scale = last.get("schedule/lr_scale")
        parts.append(f"schedule: {sched}" + (f", lr scale {scale:g}" if scale is not None else ""))
    return "done: " + "; ".join(parts)


def log_record(logger: RunLogger, kind: str, step: int, epoch: int, values: dict) -> None:
    """One metrics.jsonl record ``{kind, step, epoch, **values}`` (non-finite values as null) and its
    TensorBoard scalars at ``step``, tagged ``<kind>/<name>`` unless the name has a ``/`` already."""
    rec = {"kind": kind, "step": step, "epoch": epoch,
           **{k: (None if v is None or not np.isfinite(v) else float(v)) for k, v in values.items()}}
    logger.write(rec, step, {(k if "/" in k else f"{kind}/{k}"): v for k, v in rec.items() if k in values})


def _write_json(path: Path, obj) -> None:
    path.write_text(json.dumps(obj, indent=1))


def train_and_evaluate(cfg: Config, data_root, out, epochs: int | None = None, resume: bool = False,
                       seqs: list | None = None, body=None, log_every: int = 10, max_seconds: float | None = None,
                       quiet: bool = False) -> dict:
    """Train ``cfg`` on the MotionPRO-layout folder ``data_root`` (or given ``seqs``) into ``out``.

    Returns the last epoch's record: ``train/...`` (epoch means), ``val/...`` (the training subjects'
    validation split, which steers the schedule), ``test/...`` (the held-out subjects; SI units) and
    ``schedule/lr_scale``. ``max_seconds`` stops after the epoch during which the wall-clock budget
    ran out.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    say = (lambda *a: None) if quiet else (lambda *a: print("[pmx.estimator]", *a, flush=True))
    cfg_path = out / "config.json"
    if resume:
        if not cfg_path.is_file():
            raise CheckpointError(f"{out}: nothing to resume (no config.json)")
        saved = Config.from_dict(json.loads(cfg_path.read_text()))
        resumed = resume_config(saved, cfg, keep_optim=bool(epochs))
        if resumed.model != cfg.model:
            say(f"resuming with the run's saved config (preset {saved.preset}, ablation {saved.model.ablation})")
        cfg = resumed
    epochs = cfg.optim.epochs if epochs is None else int(epochs)
    if seqs is None:
        seqs = D.load_dataset(data_root, cfg, body, progress=not quiet)
    D.check_compatible(seqs, cfg.model)
    split = make_split(seqs, cfg)
    train_seqs, val_seqs, test_seqs = split["train"], split["val"], split["test"]
    if resume:
        split_path = out / "split.json"
        if not split_path.is_file():
            raise CheckpointError(f"{split_path}: missing; cannot check the run's split")
        check_split(json.loads(split_path.read_text()), split["record"], split_path)
        stats = D.load_stats(out / "stats.npz")
    else:
        stats = D.compute_stats(train_seqs)
        D.save_stats(stats, out / "stats.npz")
        _write_json(cfg_path, cfg.to_dict())
        _write_json(out / "split.json", split["record"])
    m = cfg.model
    win = D.make_windows([s.num_frames for s in train_seqs], m.window, cfg.data.stride)
    say(f"{len(train_seqs)} training sequences ({len(win)} windows of {m.window} frames, "
        f"{sum(s.num_frames for s in train_seqs)} frames); {len(val_seqs)} validation sequences of the training "
        f"subjects (steer the schedule); {len(test_seqs)} test sequences of the held-out subject "
        f"{'+'.join(split['record']['test_subjects']) or '(none)'}; ablation {m.ablation}, preset {cfg.preset}")
    model, state = create_train_state(cfg, cfg.data.seed)
    ckpt = Checkpointer(out / "checkpoints", max_to_keep=2)
    if resume:
        state, step, damaged = ckpt.resume(state, report=lambda msg: print(f"warning: {msg}", file=sys.stderr,
                                                                                 flush=True))
        say(f"resumed from {out / 'checkpoints' / str(step)} (epoch {int(state.epoch)}, step {int(state.step)})"
            + (f", the newest intact checkpoint (damaged: {', '.join(map(str, damaged))})" if damaged else ""))
        for p in ckpt.remove_unfinished():
            say(f"removed {p}: a checkpoint whose save was cut short")
    n_params = sum(int(np.size(x)) for x in jax.tree_util.tree_leaves(state.params))
    say(f"{n_params:,} parameters")
    train_step = make_train_step(cfg, body)
    eval_step = make_eval_step(cfg, body)
    jstats = _jnp_stats(stats)
    # metrics.jsonl starts empty, or on a resume loses the records after the checkpoint's step (logged by
    # an epoch whose checkpoint never finished: a stop, a kill), which are run again
    logger = RunLogger(out, "step", append=resume, resume_from=int(state.step) if resume else None,
                       prefix="[pmx.estimator]", quiet=quiet)
    t0 = time.time()
    last: dict = {}
    first_epoch = int(state.epoch)
    # SIGTERM / Ctrl-C: stop before the next training step (an unfinished epoch is dropped: resume is
    # per epoch) or after the epoch's checkpoint; a second one stops at once (see pmx.run.stop)
    stop = StopRequest("training step", prefix="[pmx.estimator]").install()
    where = f"epoch {int(state.epoch) + 1}"
    try:
        for epoch in range(int(state.epoch), epochs):
            where = f"epoch {epoch + 1}"
            te = time.time()
            acc, n_b = {}, 0
            for batch in D.iterate_batches(train_seqs, win, stats, m, cfg.optim.batch_size,
                                           epoch_seed=cfg.data.seed * 100003 + epoch):
                if stop:
                    raise TrainingStopped(f"{stop.name}: stopped in epoch {epoch + 1} after {n_b} training steps, "
                                          f"which are dropped (--resume runs epoch {epoch + 1} again); "
                                          f"{ckpt.final_note()}", last)
                state, metrics = train_step(state, batch, jstats)
                n_b += 1
                step = int(state.step)
                if step % log_every == 0:
                    vals = {k: float(v) for k, v in metrics.items()}
                    log_record(logger, "train", step, epoch, vals)
                    say(f"epoch {epoch + 1}/{epochs} step {step} loss {vals['loss']:.4f} "
                        f"(joints {vals['joints']:.4f} transl {vals['transl']:.4f}) lr {vals['lr']:.2e} "
                        f"{n_b * cfg.optim.batch_size / (time.time() - te):.1f} windows/s")
                for k, v in metrics.items():
                    acc[k] = acc.get(k, 0.0) + float(v)
            last = {f"train/{k}": v / max(n_b, 1) for k, v in acc.items()}
            state = state.replace(epoch=jnp.asarray(epoch + 1, jnp.int32))
            if val_seqs:
                where = f"the validation of epoch {epoch + 1}"
                last.update(validate(eval_step, state.params, val_seqs, stats, cfg, prefix="val"))
            state = schedule_update(state, epoch + 1, last["val/loss" if val_seqs else "train/loss"], cfg, epochs)
            last["schedule/lr_scale"] = float(state.lr_scale)
            if test_seqs:
                last.update(validate(eval_step, state.params, test_seqs, stats, cfg, prefix="test"))
            if val_seqs or test_seqs:
                say(f"epoch {epoch + 1} "
                    + (f"val loss {last['val/loss']:.4f} MPJPE {1e3 * last['val/MPJPE']:.1f} mm; " if val_seqs else "")
                    + (f"test MPJPE {1e3 * last['test/MPJPE']:.1f} mm GTraj {1e3 * last['test/GTraj']:.1f} mm; "
                       if test_seqs else "")
                    + f"lr scale {float(state.lr_scale):g} ({time.time() - te:.1f} s)")
            log_record(logger, "val" if val_seqs or test_seqs else "epoch", int(state.step), epoch + 1, last)
            where = f"the checkpoint of epoch {epoch + 1}"
            ckpt.save(epoch + 1, state)
            if stop and epoch + 1 < epochs:
                raise TrainingStopped(f"{stop.name}: stopped after epoch {epoch + 1}; {ckpt.final_note()}", last)
            if max_seconds is not None and time.time() - t0 > max_seconds:
                say(f"time budget of {max_seconds:.0f} s reached after epoch {epoch + 1}")
                break
    except KeyboardInterrupt:   # a second request (or one from outside the handlers): stop now
        raise TrainingStopped(f"stopped at once during {where}; {ckpt.final_note()}", last) from None
    finally:
        stop.restore()
        logger.close()
        ckpt.close()
    if last:   # how many epochs the run has trained, and how many of them this invocation
        last.update({"epochs": int(state.epoch), "epochs_this_invocation": int(state.epoch) - first_epoch,
                     "epochs_planned": epochs})
    return last
