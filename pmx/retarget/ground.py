"""Contact-aware feet: planted feet on the floor, held still, never below it; the clip on the ground.

The G1's sole is pmx's four sole spheres per foot (``g1_constants.SOLE_X/SOLE_Y/SOLE_Z/SOLE_RADIUS``
in the ``*_ankle_roll_link`` frame); its bottom is ``SOLE_Z - SOLE_RADIUS`` = -0.035 m below the
ankle-roll origin. Before IK (``plan_feet``), on the ankle targets:

1. every target is shifted vertically by one constant so the feet in contact sit on z = 0 (median
   over contact frames; without contacts, the lowest sole point of the clip goes to z = 0);
2. each contact run of a foot (the human's contact labels, ``foot_contact``) gets ONE pose: flat
   (yaw only, the run's mean heading), sole on z = 0, at the run's mean horizontal position; swing
   frames within ``blend_frames`` of a run blend linearly (slerp) into it, so there is no jump;
3. no target sole point is left below z = 0 (the target is raised where its tilt would dip a corner).

After IK, ``place_on_ground`` shifts the root so the lowest sole point of the clip is at z = 0 and
the root starts at x = y = 0.
"""

from __future__ import annotations

import numpy as np

from pmx import rotations
from pmx.body import smpl_tree
from pmx.motion import contacts as robot_contacts
from pmx.sim import g1_constants as g1

SOLE_CENTRES = np.asarray([(x, y, g1.SOLE_Z) for x in g1.SOLE_X for y in g1.SOLE_Y])   # (4, 3)
SOLE_BOTTOMS = SOLE_CENTRES - np.asarray([0.0, 0.0, g1.SOLE_RADIUS])
ANKLE_HEIGHT_FLAT = -float(SOLE_BOTTOMS[0, 2])   # 0.035 m: ankle-roll origin above a flat sole


def human_foot_contact(contact) -> np.ndarray:
    """(T, 2) [left, right] foot contacts from SMPL contact labels (T, 24): ankle OR foot joint."""
    c = np.asarray(contact, dtype=bool)
    return np.stack([c[:, list(smpl_tree.LEFT_FOOT_JOINTS)].any(-1),
                     c[:, list(smpl_tree.RIGHT_FOOT_JOINTS)].any(-1)], axis=-1)


def contact_runs(c) -> list[tuple[int, int]]:
    """[start, end) index pairs of the True runs of a 1-D boolean array."""
    c = np.asarray(c, dtype=bool).astype(np.int8)
    d = np.diff(np.concatenate([[0], c, [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def debounce(foot_contact, min_frames: int) -> np.ndarray:
    """Drop contact runs shorter than ``min_frames`` (T, 2)."""
    out = np.asarray(foot_contact, dtype=bool).copy()
    for f in range(out.shape[1]):
        for a, b in contact_runs(out[:, f]):
            if b - a < min_frames:
                out[a:b, f] = False
    return out


def sole_points(pos, rot, local=SOLE_BOTTOMS) -> np.ndarray:
    """World sole points (..., 4, 3) of ankle-roll poses ``pos`` (..., 3), ``rot`` (..., 3, 3)."""
    return np.einsum("...ij,kj->...ki", rot, local) + np.asarray(pos)[..., None, :]


def contacts_from_targets(pos, rot, fps: float) -> np.ndarray:
    """(T, 2) geometric contacts of ankle targets (T, 2, 3)/(T, 2, 3, 3) when the human has no labels,
    by the robot's rule (``pmx.motion.contacts.foot_contact_from_soles``: low and slow soles)."""
    return robot_contacts.foot_contact_from_soles(sole_points(pos, rot, SOLE_CENTRES), fps)[0]


def _heading(rot) -> np.ndarray:
    """Yaw (rad) of the x axis of rotations (..., 3, 3) projected on the ground."""
    return np.arctan2(rot[..., 1, 0], rot[..., 0, 0])


def _yaw_mat(yaw) -> np.ndarray:
    return rotations.axis_angle_to_mat(np.asarray([0.0, 0.0, float(yaw)]))


def ground_shift(pos, rot, foot_contact) -> float:
    """Vertical shift putting the soles of contact frames on z = 0 (or the clip's lowest sole)."""
    c = np.asarray(foot_contact, dtype=bool)
    bottom = sole_points(pos, rot)[..., 2].min(-1)        # (T, 2)
    if c.any():
        # Planted feet will be made flat: their ankle then sits ANKLE_HEIGHT_FLAT above the sole.
        return float(ANKLE_HEIGHT_FLAT - np.median(pos[..., 2][c]))
    return float(-bottom.min())


def plan_feet(pos, rot, foot_contact, blend_frames: int):
    """Ankle targets (T, 2, 3) and (T, 2, 3, 3) with planted feet fixed (steps 2 and 3 above), and
    the planting weight (T, 2): 1 in contact, the blend weight on swing frames near a run, else 0
    (the pipeline raises the IK weights of a foot with it, so a landing foot does not lag)."""
    pos = np.array(pos, dtype=np.float64)
    rot = np.array(rot, dtype=np.float64)
    c = np.asarray(foot_contact, dtype=bool)
    T = pos.shape[0]
    planting = c.astype(np.float64)
    for f in range(2):
        runs = contact_runs(c[:, f])
        planted_p = np.empty((len(runs), 3))
        planted_r = np.empty((len(runs), 3, 3))
        for k, (a, b) in enumerate(runs):
            heading = rot[a:b, f, :, 0]
            planted_r[k] = _yaw_mat(np.arctan2(heading[:, 1].sum(), heading[:, 0].sum()))
            planted_p[k] = (*pos[a:b, f, :2].mean(0), ANKLE_HEIGHT_FLAT)
        if not runs:
            continue
        blend_p = pos[:, f].copy()
        blend_q = rotations.mat_to_quat(rot[:, f])
        for k, (a, b) in enumerate(runs):
            blend_p[a:b] = planted_p[k]
            blend_q[a:b] = rotations.mat_to_quat(planted_r[k])
        if blend_frames > 0:
            # Distance (frames) of every swing frame to the nearest run, and that run's index.
            idx = np.arange(T)
            starts = np.asarray([a for a, _ in runs])
            ends = np.asarray([b - 1 for _, b in runs])
            d = np.minimum(np.abs(idx[:, None] - starts[None]), np.abs(idx[:, None] - ends[None]))
            near = np.argmin(d, axis=1)
            dist = d[idx, near]
            w = np.clip(1.0 - dist / float(blend_frames + 1), 0.0, 1.0)
            swing = ~c[:, f] & (w > 0)
            if swing.any():
                w_s = w[swing]
                planting[swing, f] = w_s
                blend_p[swing] = (1 - w_s)[:, None] * pos[swing, f] + w_s[:, None] * planted_p[near[swing]]
                q0 = rotations.mat_to_quat(rot[swing, f])
                q1 = rotations.mat_to_quat(planted_r[near[swing]])
                blend_q[swing] = rotations.quat_slerp(q0, q1, w_s)
        pos[:, f] = blend_p
        rot[:, f] = rotations.quat_to_mat(blend_q)
    # Step 3: no corner below the floor.
    lowest = sole_points(pos, rot)[..., 2].min(-1)          # (T, 2)
    pos[..., 2] += np.maximum(0.0, -lowest)
    return pos, rot, planting


def place_on_ground(root_pos, sole_bottom) -> tuple[np.ndarray, np.ndarray]:
    """Root positions shifted so ``min(sole_bottom) = 0`` and the first root is at x = y = 0.
    ``sole_bottom`` (T, 2): lowest sole point of each foot. Returns (root_pos, shift (3,))."""
    root_pos = np.asarray(root_pos, dtype=np.float64)
    shift = np.array([-root_pos[0, 0], -root_pos[0, 1], -float(np.min(sole_bottom))])
    return root_pos + shift, shift
