"""The one metrics module of pmx: pure numpy, no jit, SI units in and out.

Three groups:

* **Alignment** -- ``similarity_transform`` (Umeyama fit), ``apply_transform``,
  ``procrustes_align`` (per frame), ``rigid_align`` (no scale), ``first_frame_align``.
* **Imitation metrics of the paper** (one trial of the robot against its reference; Sec.
  "Pressure-Guided Humanoid Motion Imitation / Metrics"): ``success``, ``motion_completion``,
  ``foot_contact_accuracy``, ``root_position_error`` (RPE), ``root_velocity_error`` (RVE),
  ``wmpjpe``, ``mjae``, ``pmpjpe``, ``normalize_by_mc``, ``trial_metrics``, ``aggregate`` and, over
  the clips of a library, ``duration_weighted``.
* **Motion-capture metrics** (MotionPRO tables; REFERENCE section 3): ``mpjpe``, ``pmpjpe`` /
  ``pa_mpjpe``, ``pve``, ``accel_error``, ``wmpjpe_chunks`` (W-MPJPE), ``wampjpe`` (WA-MPJPE),
  ``rte``, ``jitter``, ``foot_sliding``, ``wbce``, ``gmpjpe``, ``gtraj``, ``lpm``, and
  ``to_paper_units``.

Conventions: positions are world-frame metres with z up (ground plane z = 0); time runs along axis 0;
"joints" of a position array are its second-to-last axis (J points of 3 coordinates). Every error is
returned as a python float in SI units (m, m/s, rad, m/frame^2, m/s^3); ``to_paper_units`` converts a
motion-capture value to the unit of the paper's tables. A mean over nothing (no frames, no contact)
is ``nan``.

First-frame alignment (RPE, WMPJPE). The paper computes both "after aligning the executed and
reference trajectories at the first frame to remove initial positional offset". Here that means
**translation only**: from every position of each trajectory subtract that trajectory's own root
position at frame 0 (the robot's root at frame 0 from the robot's positions, the reference's root at
frame 0 from the reference's). No rotation (yaw) is removed: a heading offset at the start is part
of the error. Consequently a constant positional offset gives zero error and an offset growing as
``d * t`` gives ``mean_t |d| t``.

Trials. A robot trajectory has one row per reference frame it reached, row ``i`` being the state at
reference frame ``i``; it is shorter than the reference when the episode ended early (fall). The
imitation metrics compare the robot's ``T_r`` rows with the first ``T_r`` rows of the reference
(a longer reference is cut; a longer robot trajectory is an error).
"""

from __future__ import annotations

import math
from typing import Any, Iterable, Literal, Mapping, get_args

import numpy as np

from pmx import finite_diff, rotations

# ---------------------------------------------------------------------------------------------
# constants

SUCCESS_ROOT_DEVIATION_M = 0.85   # a trial fails once the root deviation reaches this (m)
WHAM_CHUNK = 100                  # frames per chunk of W-MPJPE / WA-MPJPE
W_ALIGN_FRAMES = 2                # W-MPJPE fits its similarity on the first two frames of a chunk

IMITATION_ERRORS: tuple[str, ...] = ("RPE", "RVE", "WMPJPE", "MJAE", "PMPJPE")
# Against a second motion than the one the policy was given (``pmx.eval policy --ground-truth``): the
# robot's WMPJPE to the ground-truth robot motion (MC-normalised by the trial's own MC, ``_raw``
# beside it) and its FCA against the ground truth's contact labels. Present only when asked for.
GROUND_TRUTH_ERRORS: tuple[str, ...] = ("WMPJPE_gt",)
GROUND_TRUTH_RATES: tuple[str, ...] = ("FCA_gt",)

_MM = 1e3
# Paper table units (the paper's own labels): Accel m/frame^2, Jitter dm/s^3, all others mm.
_PAPER_FACTORS: dict[str, float] = {
    "MPJPE": _MM, "PMPJPE": _MM, "PA-MPJPE": _MM, "PVE": _MM, "WMPJPE": _MM, "WAMPJPE": _MM,
    "RTE": _MM, "GTRAJ": _MM, "GMPJPE": _MM, "LPM": _MM, "FS": _MM, "WBCE": _MM,
    "ACCEL": 1.0,      # m/frame^2 as labelled (no change)
    "JITTER": 10.0,    # m/s^3 -> dm/s^3
}
# The peers' codes (WHAM / GVHMR tables) report Accel in mm/frame^2 and Jitter in units of 10 m/s^3.
_PEER_FACTORS: dict[str, float] = dict(_PAPER_FACTORS, ACCEL=_MM, JITTER=0.1)
# Tables default to the peers' units: the paper's own Accel (1.5-2.4) and Jitter (2.2-6.3) columns
# have the magnitudes of WHAM's mm/frame^2 and 10 m/s^3, not of the m/frame^2 and dm/s^3 it labels
# them with (a 1.5 m/frame^2 acceleration error would be 1350 m/s^2 at 30 fps), so only these units
# make pmx's figures comparable with the paper's and the peers' tables.
UnitConvention = Literal["peers", "paper"]
UNIT_CONVENTIONS: tuple[str, ...] = get_args(UnitConvention)
DEFAULT_UNIT_CONVENTION: UnitConvention = "peers"
UNIT_LABELS: dict[str, str] = {"paper": "Jitter dm/s^3, Accel m/frame^2",
                               "peers": "Jitter 10 m/s^3, Accel mm/frame^2"}


# ---------------------------------------------------------------------------------------------
# helpers


def _f(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def _mean(x) -> float:
    x = np.asarray(x, dtype=np.float64)
    return float(x.mean()) if x.size else float("nan")


def _check_same(pred: np.ndarray, gt: np.ndarray, what: str = "pred/gt") -> None:
    if pred.shape != gt.shape:
        raise ValueError(f"{what}: shapes differ, {pred.shape} vs {gt.shape}")
    if pred.shape[-1] != 3:
        raise ValueError(f"{what}: last axis must be 3 (x, y, z), got shape {pred.shape}")


def _cut_to_robot(robot, ref) -> tuple[np.ndarray, np.ndarray]:
    """(robot, ref[:T_r]) as float64; the robot may be shorter than the reference, never longer."""
    robot, ref = _f(robot), _f(ref)
    if robot.shape[0] > ref.shape[0]:
        raise ValueError(f"robot trajectory ({robot.shape[0]} frames) is longer than the reference "
                         f"({ref.shape[0]} frames)")
    ref = ref[: robot.shape[0]]
    if robot.shape != ref.shape:
        raise ValueError(f"robot/reference shapes differ beyond the frame axis: {robot.shape} vs {ref.shape}")
    return robot, ref


# ---------------------------------------------------------------------------------------------
# alignment


def similarity_transform(src, dst, scale: bool = True, rotation: bool = True, translation: bool = True):
    """Least-squares ``dst ~ s * R @ src + t`` (Umeyama 1991), batched over leading axes.

    Args:
      src, dst: (..., M, 3) corresponding points (m).
      scale, rotation, translation: which parts to fit; a part left out is 1, I or 0.

    Returns:
      ``(s, R, t)`` with shapes (...,), (..., 3, 3), (..., 3). ``R`` is a proper rotation
      (det +1), the Kabsch fit of ``pmx.rotations.rotation_fit`` on the centred points: when the
      best orthogonal fit would be a reflection, the axis of the smallest singular value is flipped
      (Umeyama's sign fix), so a mirrored copy is *not* aligned away.
    """
    src, dst = _f(src), _f(dst)
    _check_same(src, dst, "src/dst")
    batch = src.shape[:-2]
    if translation:
        mu_s = src.mean(axis=-2)
        mu_d = dst.mean(axis=-2)
    else:
        mu_s = np.zeros(batch + (3,))
        mu_d = np.zeros(batch + (3,))
    xs = src - mu_s[..., None, :]
    xd = dst - mu_d[..., None, :]
    var_s = np.sum(xs * xs, axis=(-2, -1))                     # sum of squares (M * variance)
    if rotation:
        rot = rotations.rotation_fit(xs, xd)
        trace = np.einsum("...mi,...ij,...mj->...", xd, rot, xs)   # sum_m xd . (R xs)
    else:
        rot = np.broadcast_to(np.eye(3), batch + (3, 3)).copy()
        trace = np.sum(xd * xs, axis=(-2, -1))
    if scale:
        s = np.where(var_s > 0, trace / np.where(var_s > 0, var_s, 1.0), 1.0)
    else:
        s = np.ones(batch)
    t = mu_d - s[..., None] * np.einsum("...ij,...j->...i", rot, mu_s)
    return s, rot, t


def apply_transform(x, s, rot, t):
    """``s * R @ x + t`` for points ``x`` (..., M, 3) and a transform from ``similarity_transform``."""
    x = _f(x)
    return _f(s)[..., None, None] * np.einsum("...ij,...mj->...mi", _f(rot), x) + _f(t)[..., None, :]


def procrustes_align(pred, gt, scale: bool = True, rotation: bool = True, translation: bool = True):
    """``pred`` aligned onto ``gt`` by a similarity transform fitted separately for each frame.

    Args:
      pred, gt: (J, 3) one frame or (N, J, 3) N frames of J points (m).
    Returns:
      aligned ``pred``, same shape (m). Reflections are never used (see ``similarity_transform``).
    """
    pred, gt = _f(pred), _f(gt)
    s, rot, t = similarity_transform(pred, gt, scale, rotation, translation)
    return apply_transform(pred, s, rot, t)


def rigid_align(pred, gt):
    """``procrustes_align`` without scale: rotation + translation only. (J,3) or (N,J,3), m."""
    return procrustes_align(pred, gt, scale=False)


def first_frame_align(pos, root_pos=None):
    """Translation-only first-frame alignment (see module docstring).

    Args:
      pos: (T, ..., 3) positions over T frames (m).
      root_pos: (T, 3) the trajectory's root positions; ``None`` means ``pos`` is itself (T, 3).
    Returns:
      ``pos - root_pos[0]`` (m), same shape as ``pos``.
    """
    pos = _f(pos)
    root0 = (pos if root_pos is None else _f(root_pos))[0]
    if root0.shape != (3,):
        raise ValueError(f"root positions must be (T, 3), got frame 0 of shape {root0.shape}")
    return pos - root0


# ---------------------------------------------------------------------------------------------
# imitation metrics (one trial)


def root_deviation(robot_root_pos, ref_root_pos) -> np.ndarray:
    """(T_r,) Euclidean distance (m) of the robot root to the reference root, world frame, no alignment."""
    r, g = _cut_to_robot(robot_root_pos, ref_root_pos)
    return np.linalg.norm(r - g, axis=-1)


def success(fell: bool, root_dev, threshold: float = SUCCESS_ROOT_DEVIATION_M) -> bool:
    """A trial succeeds iff the robot did not fall and ``root_dev < threshold`` (0.85 m) on every frame.

    Args:
      fell: whether the episode ended by a fall (pass True for any early termination you count as one).
      root_dev: (T,) root deviation from the reference (m), e.g. ``root_deviation``.
    """
    dev = _f(root_dev)
    return (not bool(fell)) and bool(np.all(dev < threshold))


def motion_completion(n_completed: int, n_reference: int) -> float:
    """MC: completed frames / reference frames, in [0, 1] (0 for an empty reference)."""
    if n_reference <= 0:
        return 0.0
    return float(min(max(n_completed, 0), n_reference)) / float(n_reference)


def foot_contact_accuracy(robot_contact, ref_contact) -> float | None:
    """FCA: fraction of frames on which both feet's contact states match the reference labels.

    Args:
      robot_contact: (T_r, 2) bool [left, right] robot foot contact.
      ref_contact: (T, 2) bool reference labels (pressure-derived), or ``None`` when unavailable.
    Returns:
      a fraction in [0, 1] over the robot's frames, or ``None`` when the labels are unavailable.
    """
    if ref_contact is None:
        return None
    r = np.asarray(robot_contact).astype(bool)
    g = np.asarray(ref_contact).astype(bool)
    if r.shape[0] > g.shape[0]:
        raise ValueError("robot contact longer than the reference")
    g = g[: r.shape[0]]
    if r.shape != g.shape:
        raise ValueError(f"contact shapes differ: {r.shape} vs {g.shape}")
    return _mean(np.all(r == g, axis=-1))


def root_position_error(robot_root_pos, ref_root_pos) -> float:
    """RPE (m): mean over frames of the root distance after first-frame (translation) alignment.

    Args: robot_root_pos (T_r, 3), ref_root_pos (T, 3), world frame, m.
    """
    r, g = _cut_to_robot(robot_root_pos, ref_root_pos)
    if r.shape[0] == 0:
        return float("nan")
    return _mean(np.linalg.norm(first_frame_align(r) - first_frame_align(g), axis=-1))


def root_velocity_error(robot_root_vel, ref_root_vel) -> float:
    """RVE (m/s): mean over frames of ``|v_robot - v_ref|`` of the root linear velocity (world frame).

    Args: robot_root_vel (T_r, 3), ref_root_vel (T, 3), m/s.
    """
    r, g = _cut_to_robot(robot_root_vel, ref_root_vel)
    return _mean(np.linalg.norm(r - g, axis=-1))


def wmpjpe(robot_body_pos, ref_body_pos, robot_root_pos=None, ref_root_pos=None) -> float:
    """WMPJPE (m): mean over frames and bodies of the world-frame position error after first-frame alignment.

    Args:
      robot_body_pos: (T_r, B, 3), ref_body_pos: (T, B, 3) world positions (m).
      robot_root_pos, ref_root_pos: (T, 3) roots used for the alignment; default body 0 of each.
    """
    r, g = _cut_to_robot(robot_body_pos, ref_body_pos)
    if r.shape[0] == 0:
        return float("nan")
    rr = r[:, 0] if robot_root_pos is None else _f(robot_root_pos)
    gr = g[:, 0] if ref_root_pos is None else _f(ref_root_pos)
    return _mean(np.linalg.norm(first_frame_align(r, rr) - first_frame_align(g, gr), axis=-1))


def mjae(robot_joint_pos, ref_joint_pos) -> float:
    """MJAE (rad): mean over frames and joints of ``|q_robot - q_ref|`` (hinge angles, no wrapping).

    Args: robot_joint_pos (T_r, J), ref_joint_pos (T, J), rad.
    """
    r, g = _f(robot_joint_pos), _f(ref_joint_pos)
    if r.shape[0] > g.shape[0]:
        raise ValueError("robot joints longer than the reference")
    g = g[: r.shape[0]]
    if r.shape != g.shape:
        raise ValueError(f"joint shapes differ: {r.shape} vs {g.shape}")
    return _mean(np.abs(r - g))


def pmpjpe(pred, gt) -> float:
    """PMPJPE / PA-MPJPE (m): per-frame Procrustes (scale + rotation + translation), then mean error.

    Args: pred (N, J, 3) or (J, 3); gt the same or longer along the frame axis (cut to pred), m.
    """
    pred, gt = _f(pred), _f(gt)
    if pred.ndim == 3:
        pred, gt = _cut_to_robot(pred, gt)
    _check_same(pred, gt)
    if pred.size == 0:
        return float("nan")
    return _mean(np.linalg.norm(procrustes_align(pred, gt) - gt, axis=-1))


pa_mpjpe = pmpjpe


def normalize_by_mc(value, mc: float) -> float | None:
    """The paper's MC normalisation ``value / MC`` (inf for MC <= 0; None stays None)."""
    if value is None:
        return None
    if mc <= 0:
        return float("inf")
    return float(value) / float(mc)


def _field(obj: Any, key: str):
    if isinstance(obj, Mapping):
        return obj.get(key)
    return getattr(obj, key, None)


def _root_pos(traj) -> np.ndarray:
    p = _field(traj, "root_pos")
    if p is None:
        body = _field(traj, "body_pos_w")
        if body is None:
            raise KeyError("trajectory needs 'root_pos' (T,3) or 'body_pos_w' (T,B,3)")
        p = _f(body)[:, 0]
    return _f(p)


def _root_vel(traj, fps_fallback=None) -> np.ndarray:
    v = _field(traj, "root_lin_vel")
    if v is None:
        body = _field(traj, "body_lin_vel_w")
        if body is not None:
            return _f(body)[:, 0]
        fps = _field(traj, "fps")
        fps = fps_fallback if fps is None else fps
        if fps is None:
            raise KeyError("trajectory needs 'root_lin_vel', 'body_lin_vel_w' or 'fps' (to differentiate root_pos)")
        return finite_diff.velocity(_root_pos(traj), float(fps))
    return _f(v)


def trial_metrics(robot: Any, ref: Any, fell: bool, n_reference: int | None = None,
                  body_indices=None) -> dict:
    """All imitation metrics of one trial, raw and MC-normalised.

    Args:
      robot, ref: dicts (or objects such as ``pmx.motion.Motion``) with
        ``body_pos_w`` (T, B, 3) m, ``joint_pos`` (T, J) rad, optional ``root_pos`` (T, 3) m
        (default body 0), optional ``root_lin_vel`` (T, 3) m/s (default ``body_lin_vel_w[:, 0]``,
        else the finite difference of the root position with ``fps``, the robot falling back on the
        reference's ``fps``), optional ``foot_contact``
        (T, 2) bool. The robot has T_r <= T rows (row i at reference frame i).
      fell: whether the robot fell (the episode ended early).
      n_reference: reference length in frames for MC (default the reference's row count).
      body_indices: optional subset of bodies for WMPJPE and PMPJPE.

    Returns:
      dict with ``success`` (bool), ``SR`` (1.0/0.0), ``MC``, ``FCA`` (None when the reference has
      no ``foot_contact``), ``n_completed``, ``n_reference``, ``max_root_dev`` (m), and for each of
      RPE (m), RVE (m/s), WMPJPE (m), MJAE (rad), PMPJPE (m): ``X_raw`` and ``X = X_raw / MC``.
    """
    r_root, g_root = _root_pos(robot), _root_pos(ref)
    n_completed = int(r_root.shape[0])
    n_ref = int(g_root.shape[0] if n_reference is None else n_reference)
    mc = motion_completion(n_completed, n_ref)
    dev = root_deviation(r_root, g_root)
    ok = success(fell, dev)
    r_body, g_body = _f(_field(robot, "body_pos_w")), _f(_field(ref, "body_pos_w"))
    if body_indices is not None:
        r_body, g_body = r_body[:, body_indices], g_body[:, body_indices]
    raw = {
        "RPE": root_position_error(r_root, g_root),
        "RVE": root_velocity_error(_root_vel(robot, _field(ref, "fps")), _root_vel(ref)),
        "WMPJPE": wmpjpe(r_body, g_body, r_root, g_root),
        "MJAE": mjae(_field(robot, "joint_pos"), _field(ref, "joint_pos")),
        "PMPJPE": pmpjpe(r_body, g_body),
    }
    ref_contact = _field(ref, "foot_contact")
    rob_contact = _field(robot, "foot_contact")
    fca = None if ref_contact is None or rob_contact is None else foot_contact_accuracy(rob_contact, ref_contact)
    out: dict = {
        "success": ok, "SR": 1.0 if ok else 0.0, "MC": mc, "FCA": fca,
        "n_completed": n_completed, "n_reference": n_ref,
        "max_root_dev": float(dev.max()) if dev.size else float("nan"),
    }
    pbhc = _field(robot, "pbhc_completed")
    if pbhc is not None:   # PBHC's completion ratio: frames run before its terminations, over the clip's
        out["CR"] = motion_completion(int(pbhc), n_ref)
    for k, v in raw.items():
        out[k + "_raw"] = v
        out[k] = normalize_by_mc(v, mc)
    return out


def _mean_available(values: Iterable) -> float | None:
    vals = [float(v) for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return float(np.mean(vals)) if vals else None


def aggregate(trials: list[dict], per_trial_normalization: bool = False) -> dict:
    """Per-motion summary of ``trial_metrics`` dicts (the paper's 20 trials of one sequence).

    ``SR`` = fraction of successful trials; ``MC``, ``FCA`` and every ``X_raw`` are means over the
    trials (``nan`` values -- e.g. an empty trial -- and ``None`` are skipped; FCA is ``None`` when no
    trial has it). The MC-normalised errors ``X`` are, by default, ``mean(X_raw) / mean(MC)``: the
    paper averages each metric over the trials and normalises by MC "before comparison". With
    ``per_trial_normalization=True`` they are instead ``mean(X_raw / MC)`` over trials.
    """
    if not trials:
        raise ValueError("aggregate needs at least one trial")
    out: dict = {
        "n_trials": len(trials),
        "SR": float(np.mean([1.0 if t["success"] else 0.0 for t in trials])),
        "MC": float(np.mean([t["MC"] for t in trials])),
        "FCA": _mean_available(t.get("FCA") for t in trials),
    }
    if any("CR" in t for t in trials):
        out["CR"] = _mean_available(t.get("CR") for t in trials)
    if any("FCA_gt" in t for t in trials):
        out["FCA_gt"] = _mean_available(t.get("FCA_gt") for t in trials)
    errors = IMITATION_ERRORS + tuple(k for k in GROUND_TRUTH_ERRORS if any(k + "_raw" in t for t in trials))
    for k in errors:
        raw = _mean_available(t[k + "_raw"] for t in trials)
        out[k + "_raw"] = float("nan") if raw is None else raw
        if per_trial_normalization:
            norm = [t[k] for t in trials]
            out[k] = float(np.mean(norm))
        else:
            out[k] = normalize_by_mc(out[k + "_raw"], out["MC"])
    return out


def duration_weighted(summaries: list[dict], durations) -> dict:
    """The library's aggregate of per-clip ``aggregate`` summaries: every metric (SR, MC, FCA and
    each error, MC-normalised ``X`` and ``X_raw`` alike) is the mean over clips weighted by the clip's
    duration (seconds), ``sum_c d_c v_c / sum_c d_c`` over the clips that have the value (FCA: the
    clips with contact labels). So SR is the fraction of the library's motion time on clips whose
    trials succeed, MC the expected fraction of the library's time tracked before a fall.
    ``n_trials`` is the total, ``n_clips`` the number of clips, ``duration_s`` their total."""
    d = [float(x) for x in durations]
    if len(d) != len(summaries) or not summaries:
        raise ValueError(f"duration_weighted needs one duration per summary (got {len(d)} for {len(summaries)})")
    if any(not (x > 0) for x in d):
        raise ValueError(f"clip durations must be positive, got {d}")
    out: dict = {"n_clips": len(summaries), "n_trials": int(sum(int(s.get("n_trials", 0)) for s in summaries)),
                 "duration_s": float(sum(d))}
    keys = ["SR", "MC", "FCA"] + [k + sfx for k in IMITATION_ERRORS for sfx in ("", "_raw")]
    keys += ["CR"] if any("CR" in s for s in summaries) else []
    keys += [k for k in GROUND_TRUTH_RATES if any(k in s for s in summaries)]
    keys += [k + sfx for k in GROUND_TRUTH_ERRORS for sfx in ("", "_raw") if any(k + sfx in s for s in summaries)]
    for k in keys:
        pairs = [(w, float(s[k])) for w, s in zip(d, summaries)
                 if s.get(k) is not None and not math.isnan(float(s[k]))]
        w = sum(p[0] for p in pairs)
        out[k] = sum(p[0] * p[1] for p in pairs) / w if pairs else (None if k.startswith("FCA") else float("nan"))
    return out


# ---------------------------------------------------------------------------------------------
# motion-capture metrics (REFERENCE section 3)


def _root_relative(x: np.ndarray, root: int | None) -> np.ndarray:
    return x if root is None else x - x[..., root:root + 1, :]


def mpjpe(pred, gt, root: int | None = 0) -> float:
    """MPJPE (m): mean joint distance after subtracting each pose's root joint ``root`` (None: global).

    Args: pred, gt (N, J, 3) or (J, 3), m.
    """
    pred, gt = _f(pred), _f(gt)
    _check_same(pred, gt)
    return _mean(np.linalg.norm(_root_relative(pred, root) - _root_relative(gt, root), axis=-1))


def gmpjpe(pred, gt) -> float:
    """GMPJPE (m): MPJPE on global joints, no alignment at all. (N, J, 3), m."""
    return mpjpe(pred, gt, root=None)


def gtraj(pred_root, gt_root) -> float:
    """GTraj (m): mean global root position error, no alignment. (N, 3), m."""
    p, g = _f(pred_root), _f(gt_root)
    _check_same(p, g)
    return _mean(np.linalg.norm(p - g, axis=-1))


def lpm(pred, gt, lower_body_indices) -> float:
    """LPM (m): PMPJPE restricted to the given (lower-body) joints; Procrustes fit on those joints only."""
    idx = list(lower_body_indices)
    return pmpjpe(_f(pred)[..., idx, :], _f(gt)[..., idx, :])


def pve(pred_verts, gt_verts, pred_root=None, gt_root=None) -> float:
    """PVE (m): mean per-vertex distance; vertices are made root-relative when roots are given.

    Args:
      pred_verts, gt_verts: (N, V, 3) mesh vertices (m).
      pred_root, gt_root: optional (N, 3) root (pelvis) positions subtracted from each mesh.
    """
    p, g = _f(pred_verts), _f(gt_verts)
    _check_same(p, g)
    if pred_root is not None:
        p = p - _f(pred_root)[..., None, :]
    if gt_root is not None:
        g = g - _f(gt_root)[..., None, :]
    return _mean(np.linalg.norm(p - g, axis=-1))


def accel_error(pred, gt, root: int | None = 0) -> float:
    """Accel (m/frame^2): mean norm of the difference of second differences ``x[t+1] - 2x[t] + x[t-1]``.

    Args: pred, gt (N, J, 3), m; made root-relative on joint ``root`` first (None: global), as the
    peers compute it on root-aligned joints. N >= 3 (else nan). No fps factor: per frame squared.
    """
    pred, gt = _f(pred), _f(gt)
    _check_same(pred, gt)
    pred, gt = _root_relative(pred, root), _root_relative(gt, root)
    acc_p = pred[2:] - 2.0 * pred[1:-1] + pred[:-2]
    acc_g = gt[2:] - 2.0 * gt[1:-1] + gt[:-2]
    return _mean(np.linalg.norm(acc_p - acc_g, axis=-1))


def _chunk_errors(pred, gt, chunk: int, fit_frames: int | None) -> np.ndarray:
    pred, gt = _f(pred), _f(gt)
    _check_same(pred, gt)
    if pred.ndim != 3:
        raise ValueError(f"expected (N, J, 3), got {pred.shape}")
    errs = []
    for start in range(0, pred.shape[0], chunk):
        p, g = pred[start:start + chunk], gt[start:start + chunk]
        n_fit = p.shape[0] if fit_frames is None else min(fit_frames, p.shape[0])
        s, rot, t = similarity_transform(p[:n_fit].reshape(-1, 3), g[:n_fit].reshape(-1, 3))
        aligned = apply_transform(p.reshape(-1, 3), s, rot, t).reshape(p.shape)
        errs.append(np.linalg.norm(aligned - g, axis=-1))
    return np.concatenate(errs, axis=0) if errs else np.zeros((0,))


def wmpjpe_chunks(pred, gt, chunk: int = WHAM_CHUNK, fit_frames: int = W_ALIGN_FRAMES) -> float:
    """W-MPJPE (m) of the mocap tables: 100-frame chunks, each aligned by a similarity transform
    (scale, rotation, translation) fitted on the global joints of its first two frames and applied to
    the whole chunk; then the mean global joint error over all frames (the last chunk may be shorter).

    Args: pred, gt (N, J, 3) global joints, m.
    """
    return _mean(_chunk_errors(pred, gt, chunk, fit_frames))


def wampjpe(pred, gt, chunk: int = WHAM_CHUNK) -> float:
    """WA-MPJPE (m): as ``wmpjpe_chunks`` but the similarity is fitted on all frames of each chunk."""
    return _mean(_chunk_errors(pred, gt, chunk, None))


def rte(pred_root, gt_root) -> float:
    """RTE (m): rigid (rotation + translation, no scale) alignment of the whole root trajectory onto the
    ground truth, then the mean root position error. Not normalised by path length (the paper's mm).

    Args: pred_root, gt_root (N, 3), m.
    """
    p, g = _f(pred_root), _f(gt_root)
    _check_same(p, g)
    return _mean(np.linalg.norm(rigid_align(p, g) - g, axis=-1))


def jitter(pos, fps: float) -> float:
    """Jitter (m/s^3): mean norm of the third difference of global joint positions times fps^3.

    ``x[t+3] - 3x[t+2] + 3x[t+1] - x[t]`` times ``fps**3``. Args: pos (N, J, 3) or (N, 3), m; N >= 4.
    ``to_paper_units('Jitter', v)`` gives dm/s^3 (times 10).
    """
    x = _f(pos)
    j = (x[3:] - 3.0 * x[2:-1] + 3.0 * x[1:-2] - x[:-3]) * float(fps) ** 3
    return _mean(np.linalg.norm(j, axis=-1))


def foot_sliding(foot_pos, contact, horizontal: bool = False) -> float:
    """FS (m per frame): mean displacement of foot points between consecutive frames t, t+1 on which
    the ground truth says that point is in contact on *both* frames.

    Args:
      foot_pos: (N, F, 3) predicted foot points (m); contact: (N, F) bool ground-truth contact.
      horizontal: measure only the x-y displacement.
    Returns: mean displacement (m), nan when no point is in contact on two consecutive frames.
    """
    x = _f(foot_pos)
    c = np.asarray(contact).astype(bool)
    if c.shape != x.shape[:-1]:
        raise ValueError(f"contact {c.shape} does not match foot points {x.shape}")
    d = x[1:] - x[:-1]
    if horizontal:
        d = d[..., :2]
    both = c[1:] & c[:-1]
    return _mean(np.linalg.norm(d, axis=-1)[both])


def wbce(joint_pos, contact, ground_height: float = 0.0) -> float:
    """WBCE (m): mean ``|z - ground_height|`` of joints labelled in contact (ground plane z = 0).

    Args: joint_pos (N, J, 3) m; contact (N, J) bool. nan when nothing is in contact.
    """
    x = _f(joint_pos)
    c = np.asarray(contact).astype(bool)
    if c.shape != x.shape[:-1]:
        raise ValueError(f"contact {c.shape} does not match joints {x.shape}")
    return _mean(np.abs(x[..., 2] - ground_height)[c])


def to_paper_units(name: str, value, convention: str = DEFAULT_UNIT_CONVENTION):
    """Convert an SI value of a motion-capture metric to the unit of the paper's tables.

    ``convention="paper"`` follows the paper's labels: Accel in m/frame^2 (unchanged), Jitter in
    dm/s^3 (x10), every other mocap metric (MPJPE, PMPJPE/PA-MPJPE, PVE, WMPJPE, WAMPJPE, RTE, GTraj,
    GMPJPE, LPM, FS, WBCE) in mm (x1000). ``convention="peers"`` follows the labels of the WHAM/GVHMR
    tables the paper compares with (Accel in mm/frame^2, Jitter in units of 10 m/s^3); the paper's
    Accel/Jitter magnitudes are those, so it is the default (``DEFAULT_UNIT_CONVENTION``).
    The imitation metrics (RPE, RVE, MJAE, the imitation WMPJPE/PMPJPE) are reported in SI already.
    ``None`` stays ``None``.
    """
    if value is None:
        return None
    table = {"paper": _PAPER_FACTORS, "peers": _PEER_FACTORS}.get(convention)
    if table is None:
        raise ValueError(f"unknown convention {convention!r} (paper, peers)")
    key = name.upper().replace("_", "-")
    key = {"PA-MPJPE": "PA-MPJPE", "W-MPJPE": "WMPJPE", "WA-MPJPE": "WAMPJPE", "FOOT-SLIDING": "FS"}.get(key, key)
    if key not in table:
        raise KeyError(f"no paper unit known for metric {name!r}")
    return float(value) * table[key]
