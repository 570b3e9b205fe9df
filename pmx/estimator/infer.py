"""Inference of a trained FRAPPE++ run on a sequence, written in pmx's human npz layout.

    python -m pmx.estimator infer --ckpt RUN --seq SEQ_DIR --out OUT.npz [--smpl SMPL.pkl]

``Predictor.predict`` encodes every frame once (image and pressure encoders are per frame, run in
fixed-size chunks so they compile once), cuts the encodings into non-overlapping windows of L frames
with their N neighbours each side (the last window padded and masked), decodes the windows in fixed
batches and returns per-frame SMPL parameters and world joints. ``write_estimate`` adds contact
labels (the paper's rule on the predicted joints and the measured mat: ``pmx.data.contacts``; for a
model without the pressure branch, the geometric rule on the predicted joints alone), the
per-foot loads and the pressure offset o(t) (``pmx.data.mat.human_pressure_offset``), and saves a
``HumanMotion`` with ``pmx.data.load.save_human`` -- ready for ``pmx.retarget``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from pmx import rotations as rot
from pmx.body.kinematics import forward_kinematics_mats
from pmx.body.model import BodyModel
from pmx.data.human import HumanMotion
from pmx.data.load import add_contacts, save_human
from pmx.data.motionpro import read_sequence
from pmx.estimator import data as D
from pmx.estimator.config import Config
from pmx.estimator.model import FrappePP
from pmx.estimator.regressor import decode, rest_for
from pmx.estimator.train import create_train_state
from pmx.run.checkpoint import Checkpointer, CheckpointError


@dataclass
class Predictor:
    cfg: Config
    params: dict
    stats: dict
    run: str = ""
    encode_chunk: int = 64
    decode_batch: int = 8

    def __post_init__(self):
        self.model = FrappePP(self.cfg.model)
        model = self.model
        self._encode = jax.jit(lambda p, img, pr: model.apply(p, img, pr, method=FrappePP.encode))
        self._decode = jax.jit(lambda p, fr, fp, v: model.apply(p, fr, fp, v, method=FrappePP.decode))
        self._jstats = {k: jnp.asarray(v) for k, v in self.stats.items()}

    def encode_frames(self, image, pressure):
        """Per-frame encodings (T, W) of normalised image inputs and [0, 1] pressure maps."""
        T = image.shape[0]
        n = self.encode_chunk
        pad = (-T) % n
        img = np.concatenate([image, np.repeat(image[-1:], pad, axis=0)]) if pad else image
        pr = None
        if pressure is not None:
            pr = np.concatenate([pressure, np.repeat(pressure[-1:], pad, axis=0)]) if pad else pressure
        f_rgb, f_p = [], []
        for s in range(0, T + pad, n):
            a, b = self._encode(self.params, img[s:s + n], None if pr is None else pr[s:s + n])
            f_rgb.append(a)
            f_p.append(b)
        f_rgb = jnp.concatenate(f_rgb)[:T]
        f_p = None if pressure is None else jnp.concatenate(f_p)[:T]
        return f_rgb, f_p

    def predict(self, seq: D.SequenceArrays, body=None) -> dict:
        """Per-frame prediction: ``rotmats`` (T, 24, 3, 3), ``betas`` (T, 10), ``height`` (T,), ``transl``
        (T, 3), ``joints`` (T, 24, 3), ``joint_rot`` (T, 24, 3, 3) -- world, m."""
        m = self.cfg.model
        D.check_compatible([seq], m)
        image = D.normalise_image(seq.image, self.stats, m)
        pressure = seq.pressure.astype(np.float32) / 255.0 if m.uses_pressure else None
        f_rgb, f_p = self.encode_frames(image, pressure)
        T, L = seq.num_frames, m.window
        win = D.make_windows([T], L, L)
        padded, n_real = D.pad_windows(win, self.decode_batch)
        idx, valid = D.context_indices(padded.start, np.full(len(padded), T), L, m.neighbours)
        thetas = []
        for s in range(0, len(padded), self.decode_batch):
            sl = slice(s, s + self.decode_batch)
            thetas.append(self._decode(self.params, f_rgb[idx[sl]], None if f_p is None else f_p[idx[sl]],
                                       jnp.asarray(valid[sl])))
        theta = jnp.concatenate(thetas)[:n_real].reshape(-1, thetas[0].shape[-1])[:T]
        pred = decode(theta, self._jstats)
        posed = forward_kinematics_mats(pred["rotmats"], rest_for(body, pred["betas"], pred["height"]),
                                        pred["transl"])
        out = {k: np.asarray(v) for k, v in pred.items()}
        out["joints"] = np.asarray(posed.joints)
        out["joint_rot"] = np.asarray(posed.rotations)
        return out


ESTIMATOR_CONFIG_KEYS = ("model", "loss", "optim", "data")   # Config.from_dict's sections


def load_predictor(run_dir, step: int | None = None) -> Predictor:
    """A ``Predictor`` from a training run directory (config.json, stats.npz, checkpoints/)."""

    run = Path(run_dir)
    cfg_path = run / "config.json"
    if not cfg_path.is_file():
        raise CheckpointError(f"{run}: not a FRAPPE++ run directory (no config.json)")
    try:
        saved = json.loads(cfg_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise CheckpointError(f"{cfg_path}: not JSON ({e})") from None
    missing = [k for k in ESTIMATOR_CONFIG_KEYS if not isinstance(saved, dict) or k not in saved]
    if missing:
        kind = ("a policy run's (python -m pmx.train_policy)" if isinstance(saved, dict) and "ppo" in saved
                else "no estimator run's")
        raise CheckpointError(f"{cfg_path}: {kind} config, it lacks {missing}: give --ckpt the folder that "
                              "python -m pmx.estimator train --out wrote")
    try:
        cfg = Config.from_dict(saved)
    except (KeyError, TypeError, ValueError) as e:
        raise CheckpointError(f"{cfg_path}: unreadable estimator config ({type(e).__name__}: {e})") from None
    stats = D.load_stats(run / "stats.npz")
    _, template = create_train_state(cfg, cfg.data.seed)
    ckpt = Checkpointer(run / "checkpoints")
    try:
        state, _ = ckpt.restore(template, step)
    finally:
        ckpt.close()
    return Predictor(cfg=cfg, params=state.params, stats=stats, run=str(run))


def to_human(pred: dict, seq, fps: float, source: str, metadata: dict, use_mat: bool = True):
    """``HumanMotion`` of a prediction with contacts, loads and pressure offset from the mat
    (``seq`` a ``MotionProSequence``), or from the predicted geometry when the sequence has no
    pressure or ``use_mat`` is False: a model that does not read the mat (the w/o-pressure
    ablation, the RGB-only stand-in) must not take its contact labels and o(t) from it."""

    joints, jrot = pred["joints"].astype(np.float64), pred["joint_rot"].astype(np.float64)
    height = float(np.mean(pred["height"]))
    aa = np.asarray(rot.mat_to_axis_angle(pred["rotmats"].astype(np.float64)))
    mat_used = seq.pressure is not None and use_mat
    motion = HumanMotion(fps=float(fps), global_orient=aa[:, 0], body_pose=aa[:, 1:],
                         transl=pred["transl"].astype(np.float64), joints=joints, joint_rot=jrot,
                         betas=np.mean(pred["betas"], axis=0).astype(np.float64), height=height,
                         pressure=seq.pressure if mat_used else None, mat=seq.mat, source=source, metadata=metadata)
    # the one rule of pmx.data.load: the mat's labels and sums when given, else the geometric rule and
    # the CoM split of body weight (no mat noise floor); the mat itself is not kept in the estimate
    return add_contacts(motion.validate()).replace(pressure=None).validate()


def infer_sequence(run_dir, seq_dir, out_path, smpl_path=None, predictor: Predictor | None = None) -> dict:
    """Run a trained model on one MotionPRO-layout folder and write ``out_path`` (pmx human npz).
    Returns a summary dict (frames, seconds, fps)."""
    import time

    pr = predictor or load_predictor(run_dir)
    body = None
    if smpl_path is not None:
        body = BodyModel.from_file(smpl_path)
    seq = read_sequence(seq_dir, fps=pr.cfg.data.fps, features_name=pr.cfg.data.features_name)
    arrays = D.from_sequence(seq, None, name=str(seq_dir), m=pr.cfg.model, crop_scale=pr.cfg.data.crop_scale)
    t0 = time.time()
    pred = pr.predict(arrays, body)
    dt = time.time() - t0
    meta = {"estimator": "FRAPPE++", "run": pr.run, "ablation": pr.cfg.model.ablation, "preset": pr.cfg.preset,
            "sequence": str(seq_dir), "body_model": "smpl file" if body is not None else "builtin"}
    # contacts and o(t) from the mat only for a model that reads it
    motion = to_human(pred, seq, seq.fps, source=str(out_path), metadata=meta, use_mat=pr.cfg.model.uses_pressure)
    Path(out_path).parent.mkdir(parents=True, exist_ok=True)
    save_human(motion, out_path)
    if body is not None and body.has_mesh:
        verts = body.forward(motion.global_orient, motion.body_pose, motion.transl, motion.betas).vertices
        np.save(Path(out_path).with_suffix(".vertices.npy"), np.asarray(verts, np.float32))
    return {"frames": arrays.num_frames, "seconds": dt, "fps": arrays.num_frames / max(dt, 1e-9)}
