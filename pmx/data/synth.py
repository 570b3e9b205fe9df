"""Synthetic MotionPRO-style sequences: what the mat and the camera would have seen of a motion.

    seq = synthesize(motion, SynthConfig(occlusion=0.2, camera_drift_m=0.3), "out/20260101/S01/squat")

From any ``HumanMotion`` (BVH, AMASS, pmx's simple motions) this writes one sequence folder in the
released MotionPRO layout (``pmx.data.motionpro.write_sequence``; read back by ``read_sequence``):

- ``pressure.npz``: the mat (``pmx.data.pressure_synth``: sole-point footprints, CoM lever-rule load
  split, zero in flight, noise, 8-bit quantisation, dead band, saturation);
- ``color/000000.png ...``: RGB frames of the posed body from a calibrated pinhole camera
  (``pmx.data.render``; MuJoCo offscreen), with optional occluder rectangles and camera-height drift;
- ``smpl.npy`` (betas, body_pose (T, 69), global_orient, transl, in pmx's z-up world, so
  ``world_from_smpl`` is the identity), ``keypoints.npy`` (T, 24, 3) world joints, ``bbox.npy``
  (T, 6) ``[i, x1, y1, x2, y2, score]``, ``contact.npy`` (T, 24) by the paper's rule on the synthetic
  mat (``pmx.data.contacts.contact_labels``), ``features.npy`` (T, D) (``pmx.data.image_features``);
- pmx extras: ``keypoints2d.npy`` (T, 24, 3) ``[u, v, visible]``, ``camera.npz`` (K, per-frame R, t,
  position; OpenCV axes), ``synth_loads.npz`` (commanded per-foot loads, support, CoM) and
  ``synth.json`` (config, camera, occlusion events, subject, summary). ``meta.json`` gains
  ``subject_height_m`` and ``synth``.

Placement: the motion is shifted horizontally so its mean sole-point position lies at the mat
centre, and vertically so the floor (2nd percentile of the per-frame lowest sole point) is z = 0
(both shifts recorded). The mat's contact height adapts to how the clip's planted feet hover
(``stance_contact_height``: 2 cm for exactly grounded motions, up to 6 cm for fitted mocap).
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from pmx import finite_diff
from pmx.body import feet
from pmx.body.smpl_tree import NUM_BODY_JOINTS
from pmx.data import image_features as imf, render
from pmx.data.contacts import contact_labels
from pmx.data.human import HumanMotion, MatGeometry
from pmx.data.motionpro import MotionProSequence, read_sequence, write_sequence
from pmx.data.pressure_synth import PressureSynthConfig, synthesize_pressure
from pmx.data.resample import resample_human
from pmx.progress import progress


@dataclasses.dataclass(frozen=True)
class SynthConfig:
    """Everything that shapes a synthetic sequence (units in the names; defaults are small/fast)."""

    fps: float = 30.0
    width: int = 160
    height: int = 120
    camera: render.CameraConfig | None = None   # None: CameraConfig(width, height) with the drift below
    occlusion: float = 0.0                      # fraction of frames with an occluder over the person
    camera_drift_m: float = 0.0                 # camera height change over the sequence
    seed: int = 0
    mat: MatGeometry = MatGeometry()
    pressure: PressureSynthConfig = PressureSynthConfig()
    render: render.RenderConfig = render.RenderConfig()
    feature_dim: int = imf.FEATURE_DIM
    feature_seed: int = 0
    image_format: str = "png"                   # png or jpg
    write_rgb: bool = True                      # False: no color/ frames and no features
    centre_on_mat: bool = True
    ground_percentile: float = 2.0              # floor = this percentile of the per-frame lowest sole point
    auto_contact_height: bool = True            # adapt the mat's contact height to how the clip's feet hover
    show_progress: bool = True

    def camera_config(self) -> render.CameraConfig:
        """``camera`` (or the default camera at ``width`` x ``height``), with ``camera_drift_m`` when set."""
        base = self.camera if self.camera is not None else render.CameraConfig(width=self.width, height=self.height)
        return dataclasses.replace(base, drift_m=self.camera_drift_m) if self.camera_drift_m else base

    def validate(self) -> "SynthConfig":
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"synth: fps must be positive, got {self.fps}")
        if not 0.0 <= self.occlusion <= 1.0:
            raise ValueError(f"synth: occlusion must be a fraction in [0, 1], got {self.occlusion}")
        if self.image_format not in ("png", "jpg"):
            raise ValueError(f"synth: image_format must be png or jpg, got {self.image_format!r}")
        if self.width < 8 or self.height < 8:
            raise ValueError(f"synth: resolution {self.width}x{self.height} is too small")
        return self


def head(motion: HumanMotion, num_frames: int) -> HumanMotion:
    """The first ``num_frames`` frames of a motion."""
    if num_frames < 1:
        raise ValueError(f"{motion.source}: asked for {num_frames} frames")
    n = min(int(num_frames), motion.num_frames)
    cut = {k: getattr(motion, k)[:n] for k in ("global_orient", "body_pose", "transl", "joints", "joint_rot")}
    for k in ("contact", "foot_load", "pressure_offset", "pressure"):
        v = getattr(motion, k)
        cut[k] = None if v is None else v[:n]
    return motion.replace(**cut)


def place_on_mat(motion: HumanMotion, mat: MatGeometry, centre: bool = True,
                 ground_percentile: float = 2.0) -> tuple[HumanMotion, np.ndarray]:
    """Shift the motion so its mean sole point is over the mat centre and the floor is z = 0.

    The floor is the ``ground_percentile``-th percentile of the per-frame lowest sole point (the
    minimum at 0; a small percentile ignores a few frames of a mocap foot dipping through the floor).
    Returns the shifted motion and the shift (3,) (m)."""
    soles = feet.sole_points(np.asarray(motion.joints, float), np.asarray(motion.joint_rot, float), motion.height)
    shift = np.zeros(3)
    if centre:
        mat_c = np.array([mat.origin_x + 0.5 * mat.rows * mat.cell_m, mat.origin_y + 0.5 * mat.cols * mat.cell_m])
        shift[:2] = mat_c - soles[..., :2].reshape(-1, 2).mean(axis=0)
    shift[2] = -np.percentile(soles[..., 2].min(axis=(1, 2)), ground_percentile)
    return motion.replace(joints=motion.joints + shift, transl=motion.transl + shift), shift


def stance_contact_height(soles, fps: float, base: float = 0.02, margin: float = 0.015,
                          speed_mps: float = 0.25, cap: float = 0.06) -> float:
    """Contact height for the mat model that fits how a clip's feet hover when planted.

    Planted = the foot's sole centroid moves slower than ``speed_mps`` horizontally; the result is the
    median lowest-sole height over planted frames plus ``margin``, within [``base``, ``cap``] m. Exactly
    grounded clips (pmx's simple motions) get ``base``; mocap fitted to SMPL, whose planted feet often
    float 1-3 cm, gets a larger band so its stance still loads the mat."""
    s = np.asarray(soles, dtype=np.float64)
    if s.shape[0] < 3:
        return base
    c = s[..., :2].mean(axis=2)                                      # (T, 2, 2)
    speed = np.linalg.norm(finite_diff.velocity(c, fps), axis=-1)   # (T, 2)
    low = s[..., 2].min(axis=2)
    planted = speed < speed_mps
    if not planted.any():
        return base
    return float(np.clip(np.median(low[planted]) + margin, base, cap))


def _save_frames(frames, folder: Path, fmt: str, show: bool) -> list[Path]:
    from PIL import Image
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob("*"):
        if old.suffix.lower() in (".png", ".jpg", ".jpeg"):
            old.unlink()
    paths = []
    for t in progress(range(len(frames)), desc=f"write {folder.parent.name}", enabled=None if show else False):
        p = folder / f"{t:06d}.{fmt}"
        img = Image.fromarray(frames[t])
        if fmt == "png":
            img.save(p, compress_level=1)
        else:
            img.save(p, quality=92)
        paths.append(p)
    return paths


def synthesize(motion: HumanMotion, cfg: SynthConfig = SynthConfig(), out_dir=".") -> MotionProSequence:
    """Write one synthetic MotionPRO sequence for ``motion`` into ``out_dir``; return it as read back."""

    cfg.validate()
    t_start = time.perf_counter()
    out = Path(out_dir)
    motion = motion.validate()
    source = motion.source or "<human motion>"
    if motion.num_frames < 1:
        raise ValueError(f"{source}: the motion has no frames; nothing to synthesize")
    if abs(motion.fps - cfg.fps) > 1e-9:
        motion = resample_human(motion, cfg.fps)
    motion, shift = place_on_mat(motion, cfg.mat, cfg.centre_on_mat, cfg.ground_percentile)
    T, H = motion.num_frames, float(motion.height)
    joints = np.asarray(motion.joints, dtype=np.float64)
    rots = np.asarray(motion.joint_rot, dtype=np.float64)
    where = f"synth of {source}"

    soles = feet.sole_points(joints, rots, H)
    pcfg = cfg.pressure
    if cfg.auto_contact_height:
        pcfg = dataclasses.replace(pcfg, contact_height_m=stance_contact_height(
            soles, cfg.fps, base=cfg.pressure.contact_height_m))
    ps = synthesize_pressure(soles, joints, cfg.mat, H, pcfg, seed=cfg.seed, where=where)
    pressure = ps.counts.astype(np.float64) / 255.0
    contact = contact_labels(joints, pressure, cfg.mat, where=where)

    cam_cfg = cfg.camera_config()
    mat_c = (cfg.mat.origin_x + 0.5 * cfg.mat.rows * cfg.mat.cell_m, cfg.mat.origin_y + 0.5 * cfg.mat.cols * cfg.mat.cell_m)
    cam = render.camera_track(cam_cfg, T, centre_xy=mat_c)
    boxes = render.bounding_boxes(joints, cam, H)
    events = render.occlusion_events(T, boxes, cfg.occlusion, cfg.fps, seed=cfg.seed + 1)
    kp2d = render.keypoints_2d(joints, cam, events)

    rgb_paths, features = [], None
    t_render = 0.0
    if cfg.write_rgb:
        t0 = time.perf_counter()
        with render.BodyRenderer(joints, H, cam, cfg.mat, cfg.render) as r:
            frames = np.empty((T, cam.height, cam.width, 3), dtype=np.uint8)
            for t in progress(range(T), desc=f"render {out.name}", enabled=None if cfg.show_progress else False):
                frames[t] = r.render(t)
        frames = render.apply_occlusion(frames, events)
        t_render = time.perf_counter() - t0
        features = imf.image_features(frames, boxes, kp2d, cam.K, cfg.feature_dim, cfg.feature_seed)
        rgb_paths = _save_frames(frames, out / "color", cfg.image_format, cfg.show_progress)

    smpl = {"betas": np.asarray(motion.betas, dtype=np.float64)[:10],
            "body_pose": np.asarray(motion.body_pose).reshape(T, 3 * NUM_BODY_JOINTS),
            "global_orient": np.asarray(motion.global_orient), "transl": np.asarray(motion.transl)}
    seq = MotionProSequence(
        folder=out, pressure=pressure, smpl=smpl, fps=cfg.fps, rgb_paths=rgb_paths, bbox=boxes,
        features=features, keypoints=joints, contact=contact, mat=cfg.mat,
        metadata={"features_name": "features.npy", "source": f"pmx synth of {source}",
                  "world_from_smpl": np.eye(3).tolist()})
    write_sequence(out, seq, source=f"pmx synth of {source}")

    np.save(out / "keypoints2d.npy", kp2d)
    np.savez(out / "camera.npz", **cam.to_npz_dict())
    np.savez(out / "synth_loads.npz", foot_load=ps.loads.foot_load, foot_contact=ps.loads.foot_contact,
             right_share=ps.loads.right_share, com=ps.com)
    flight = ~ps.loads.foot_contact.any(axis=1)
    m = cfg.mat
    off_mat = ((soles[..., 0] < m.origin_x) | (soles[..., 0] > m.origin_x + m.rows * m.cell_m)
               | (soles[..., 1] < m.origin_y) | (soles[..., 1] > m.origin_y + m.cols * m.cell_m))
    info = {
        "generator": "pmx.data.synth", "source": source, "source_metadata_keys": sorted(motion.metadata),
        "frames": T, "fps": cfg.fps, "subject_height_m": H, "subject_mass_kg": ps.mass_kg,
        "placement_shift_m": shift.tolist(),
        "camera": {"K": cam.K.tolist(), "width": cam.width, "height": cam.height,
                   "R_world_to_camera": cam.R[0].tolist(), "position_first": cam.position[0].tolist(),
                   "position_last": cam.position[-1].tolist(), "drift_m": cam_cfg.drift_m,
                   "convention": "OpenCV: x_cam = R x_world + t; u right, v down; per-frame in camera.npz"},
        "occlusion": {"fraction": cfg.occlusion, "events": events,
                      "occluded_frames": int(sum(e["stop"] - e["start"] for e in events)),
                      "mask": "pmx.data.render.occlusion_mask(events, T, W, H)"},
        "features": {"name": "features.npy", "dim": cfg.feature_dim if features is not None else 0,
                     "function": "pmx.data.image_features.image_features", "seed": cfg.feature_seed,
                     "note": "stand-in for MotionPRO's CLIFF/HRNet-W48 features"},
        "pressure": dataclasses.asdict(pcfg),
        "summary": {"flight_frames": int(flight.sum()),
                    "double_support_frames": int(ps.loads.foot_contact.all(axis=1).sum()),
                    "saturated_cells": int((ps.counts == 255).sum()),
                    "sole_points_off_mat_fraction": float(off_mat.mean()),
                    "max_count": int(ps.counts.max()) if ps.counts.size else 0,
                    "render_fps": T / t_render if t_render > 0 else None,
                    "seconds": time.perf_counter() - t_start},
        "config": {k: v for k, v in dataclasses.asdict(cfg).items() if k not in ("pressure", "mat", "render", "camera")},
    }
    (out / "synth.json").write_text(json.dumps(info, indent=1))
    meta = json.loads((out / "meta.json").read_text())
    meta.update(subject_height_m=H, synth="synth.json")
    if motion.metadata.get("rest_joints") is not None:   # the motion's own skeleton (BVH rest="scaled"/"bvh")
        meta["rest_joints"] = np.asarray(motion.metadata["rest_joints"], dtype=np.float64).tolist()
    (out / "meta.json").write_text(json.dumps(meta, indent=1))
    return read_sequence(out)
