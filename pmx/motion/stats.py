"""Summary statistics of a motion (what ``python -m pmx.motion info`` prints)."""

from __future__ import annotations

import numpy as np

from pmx.motion import build, kinematics
from pmx.motion.format import Motion

SINGLE_SUPPORT_TOL = 1e-3  # |o| or |o - 1| below this counts as single support


def offset_regimes(offset) -> dict:
    """Fractions of frames in each pressure-offset regime (left only ~0, right only ~1, both, airborne 2)."""
    o = np.asarray(offset, dtype=np.float64)
    left = o < SINGLE_SUPPORT_TOL
    right = np.abs(o - 1.0) < SINGLE_SUPPORT_TOL
    air = o > 1.5
    double = ~(left | right | air) & (o < 1.0)
    n = max(len(o), 1)
    return {"double_support": float(double.sum() / n), "single_left": float(left.sum() / n),
            "single_right": float(right.sum() / n), "airborne": float(air.sum() / n)}


def joint_limit_violations(motion: Motion, model=None) -> dict:
    """Frames x joints outside ``model.jnt_range`` (limited joints), and the worst one."""
    model = model or kinematics.train_model()
    count, worst, worst_margin, worst_frame = 0, None, 0.0, None
    for j, name in enumerate(motion.joint_names):
        jid = model.joint(name).id
        if not model.jnt_limited[jid]:
            continue
        lo, hi = model.jnt_range[jid]
        q = motion.joint_pos[:, j].astype(np.float64)
        margin = np.minimum(q - lo, hi - q)  # negative outside the range
        count += int(np.sum(margin < 0))
        i = int(np.argmin(margin))
        if worst is None or margin[i] < worst_margin:
            worst, worst_margin, worst_frame = name, float(margin[i]), i
    return {"count": count, "worst_joint": worst, "worst_margin_rad": worst_margin, "worst_frame": worst_frame}


def motion_summary(motion: Motion, model=None) -> dict:
    """JSON-ready summary: size, contacts, pressure-offset statistics, joint limits, foot height."""
    o = motion.pressure_offset.astype(np.float64)
    c = motion.foot_contact
    kin = build.motion_kinematics(motion, model)
    bottom = kinematics.sole_bottom_height(kin.sole_pos_w)
    # per foot and frame, the lowest and the highest sole point: a foot resting flat on the floor has
    # both near 0; a floating foot has a lowest point above it, a tilted one a spread between them
    top = kinematics.sole_top_height(kin.sole_pos_w)
    return {
        "frames": motion.num_frames,
        "fps": motion.fps,
        "duration_s": motion.duration,
        "joints": len(motion.joint_names),
        "bodies": len(motion.body_names),
        "contact_fraction": {"left": float(c[:, 0].mean()), "right": float(c[:, 1].mean())},
        "airborne_fraction": float(np.mean(~c[:, 0] & ~c[:, 1])),
        "pressure_offset": {"mean": float(o.mean()), "min": float(o.min()), "max": float(o.max()),
                            **offset_regimes(o)},
        "joint_limit_violations": joint_limit_violations(motion, model),
        "lowest_foot_height_m": float(bottom.min()),
        "sole_height_median_m": {side: {"lowest": float(np.median(bottom[:, i])), "highest": float(np.median(top[:, i]))}
                                 for i, side in enumerate(("left", "right"))},
        "pressure_source": motion.metadata.get("pressure_source", "unknown"),
        "source_format": motion.metadata.get("source_format", "unknown"),
    }
