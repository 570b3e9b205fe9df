"""Summary statistics of a motion (what ``python -m pmx.motion info`` prints)."""

from __future__ import annotations

import numpy as np

from pmx.motion import build, kinematics
from pmx.motion.format import Motion
from pmx.g1 import constants as g1

SINGLE_SUPPORT_TOL = 1e-3  # |o| or |o - 1| below this counts as single support
# a frame is stable when its CoM's ground projection lies within this distance of the support
# polygon of the sole-sphere centres: the spheres' radius, the edge of the contact patch
STABILITY_TOL_M = g1.SOLE_RADIUS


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


def convex_hull(points) -> np.ndarray:
    """(K, 2) counter-clockwise convex hull of 2-D ``points`` (Andrew's monotone chain)."""
    pts = sorted({(float(x), float(y)) for x, y in np.asarray(points, dtype=np.float64)})
    if len(pts) <= 2:
        return np.asarray(pts)

    def half(seq):
        out = []
        for p in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (p[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])) <= 0:
                out.pop()
            out.append(p)
        return out
    lower, upper = half(pts), half(pts[::-1])
    return np.asarray(lower[:-1] + upper[:-1])


def distance_outside(point, hull) -> float:
    """Distance from ``point`` (2,) to the convex polygon ``hull`` (K, 2, counter-clockwise); 0 inside."""
    p, h = np.asarray(point, dtype=np.float64), np.asarray(hull, dtype=np.float64)
    if len(h) == 0:
        return float("inf")
    if len(h) >= 3:
        a, b = h, np.roll(h, -1, axis=0)
        cross = (b[:, 0] - a[:, 0]) * (p[1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (p[0] - a[:, 0])
        if np.all(cross >= 0):
            return 0.0
    else:
        a, b = h, np.roll(h, -1, axis=0)
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, axis=1) / np.maximum(np.sum(ab * ab, axis=1), 1e-18), 0.0, 1.0)
    return float(np.min(np.linalg.norm(a + t[:, None] * ab - p, axis=1)))


def com_support_distance(com_w, sole_pos_w, foot_contact) -> np.ndarray:
    """(T,) distance of the CoM's ground projection outside the support polygon, the convex hull of
    the sole-sphere centres (x, y) of the feet in contact; inf on frames with no foot in contact."""
    com, soles, contact = np.asarray(com_w), np.asarray(sole_pos_w), np.asarray(foot_contact, bool)
    out = np.full(len(com), np.inf)
    for i in range(len(com)):
        pts = soles[i][contact[i]].reshape(-1, 3)[:, :2]
        if len(pts):
            out[i] = distance_outside(com[i, :2], convex_hull(pts))
    return out


def stability_report(com_w, sole_pos_w, foot_contact, fps: float, tol: float = STABILITY_TOL_M) -> dict:
    """PBHC's physics-based motion filter as a report: a frame passes when its CoM projects within
    ``tol`` of the support polygon (airborne frames do not pass). The fraction of frames that pass,
    the longest stretch that does not (first / last frame, inclusive, and its duration), and whether
    the first and the last frame pass (PBHC's filter also asks that)."""
    dist = com_support_distance(com_w, sole_pos_w, foot_contact)
    ok = dist <= tol
    n = len(ok)
    best, start = None, None
    for i, good in enumerate(np.append(ok, True)):
        if not good and start is None:
            start = i
        elif good and start is not None:
            if best is None or i - start > best[1] - best[0] + 1:
                best = (start, i - 1)
            start = None
    worst = None if best is None else {"start_frame": int(best[0]), "end_frame": int(best[1]),
                                       "frames": int(best[1] - best[0] + 1),
                                       "duration_s": float((best[1] - best[0] + 1) / fps)}
    finite = dist[np.isfinite(dist)]
    return {"tolerance_m": float(tol), "pass_fraction": float(ok.mean()) if n else 0.0,
            "airborne_frames": int(np.sum(~np.isfinite(dist))),
            "max_distance_m": float(finite.max()) if len(finite) else None,
            "first_frame_passes": bool(ok[0]) if n else False, "last_frame_passes": bool(ok[-1]) if n else False,
            "worst_stretch": worst}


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
        "com_stability": stability_report(kin.com_w, kin.sole_pos_w, c, motion.fps),
        "pressure_source": motion.metadata.get("pressure_source", "unknown"),
        "source_format": motion.metadata.get("source_format", "unknown"),
        # the source file's own bodies against pmx's FK of its qpos (qpos-layout npz only)
        "source_body_offset_m": motion.metadata.get("fk_body_pos_offset_m"),
    }
