"""Forward kinematics over SMPL's tree, batched over leading axes, numpy or jax (jit/vmap-able).

SMPL's convention: joint i's local rotation acts about joint i's rest position; the pelvis rotates
about its own rest position and ``transl`` is added afterwards, so ``joints[..., 0] = rest[0] + transl``.
The loop below runs over the 24 joints of the fixed tree (unrolled once under ``jit``), never over
frames or batch entries.
"""

from __future__ import annotations

from typing import NamedTuple

from pmx import rotations as rot
from pmx.body.smpl_tree import NUM_BODY_JOINTS, NUM_JOINTS, PARENTS
from pmx.xp import xp_of


class Posed(NamedTuple):
    joints: object        # (..., 24, 3) world joint positions
    rotations: object     # (..., 24, 3, 3) world (global) joint rotations
    transforms: object    # (..., 24, 4, 4) rest-to-posed transforms G_i (for skinning)
    vertices: object = None  # (..., V, 3) skinned mesh vertices when a model file is loaded


def pose_to_mats(global_orient, body_pose):
    """Axis-angle ``global_orient`` (..., 3) and ``body_pose`` (..., 69 or 23, 3) -> (..., 24, 3, 3)."""
    xp = xp_of(global_orient, body_pose)
    bp = body_pose
    if bp.shape[-1] == 3 * NUM_BODY_JOINTS and (bp.ndim == global_orient.ndim):
        bp = bp.reshape(bp.shape[:-1] + (NUM_BODY_JOINTS, 3))
    if bp.shape[-2:] != (NUM_BODY_JOINTS, 3):
        raise ValueError(f"body_pose has shape {tuple(body_pose.shape)}; expected (..., 69) or (..., 23, 3)")
    aa = xp.concatenate([global_orient[..., None, :], bp], axis=-2)
    return rot.axis_angle_to_mat(aa)


def forward_kinematics_mats(local_rots, rest, transl=None) -> Posed:
    """FK from local rotation matrices (..., 24, 3, 3) and rest joints (24, 3) or (..., 24, 3)."""
    xp = xp_of(local_rots, rest)
    if local_rots.shape[-3:] != (NUM_JOINTS, 3, 3):
        raise ValueError(f"local rotations have shape {tuple(local_rots.shape)}; expected (..., 24, 3, 3)")
    batch = local_rots.shape[:-3]
    rest = xp.broadcast_to(rest, batch + (NUM_JOINTS, 3))
    g_rot = [None] * NUM_JOINTS
    g_pos = [None] * NUM_JOINTS
    for i, p in enumerate(PARENTS):
        if p < 0:
            g_rot[i] = local_rots[..., i, :, :]
            g_pos[i] = rest[..., i, :]
        else:
            g_rot[i] = g_rot[p] @ local_rots[..., i, :, :]
            bone = rest[..., i, :] - rest[..., p, :]
            g_pos[i] = g_pos[p] + (g_rot[p] @ bone[..., None])[..., 0]
    R = xp.stack(g_rot, axis=-3)
    J = xp.stack(g_pos, axis=-2)
    if transl is not None:
        J = J + transl[..., None, :]
    # G_i maps a rest-pose point x to R_i (x - rest_i) + J_i.
    t = J - (R @ rest[..., None])[..., 0]
    top = xp.concatenate([R, t[..., None]], axis=-1)
    bottom = xp.broadcast_to(xp.asarray([0.0, 0.0, 0.0, 1.0], dtype=top.dtype), top.shape[:-2] + (1, 4))
    return Posed(J, R, xp.concatenate([top, bottom], axis=-2))


def forward_kinematics(global_orient, body_pose, transl, rest) -> Posed:
    """SMPL FK from axis-angle parameters; ``rest`` from ``skeleton.rest_joints`` or a model file."""
    return forward_kinematics_mats(pose_to_mats(global_orient, body_pose), rest, transl)


def rest_from_posed(joints, rotations, transl):
    """The rest joints (24, 3) that produced posed ``joints`` (T, 24, 3) / ``rotations`` (T, 24, 3, 3).

    Inverts FK: ``rest_i - rest_parent = R_parent^T (J_i - J_parent)`` and ``rest_0 = J_0 - transl``,
    averaged over frames (exact for a rigid skeleton). Lets a motion be re-posed (resampling, edits)
    with its own bone lengths when the body model that made it is not at hand.
    """
    import numpy as np

    J = np.asarray(joints, dtype=np.float64).reshape(-1, NUM_JOINTS, 3)
    R = np.asarray(rotations, dtype=np.float64).reshape(-1, NUM_JOINTS, 3, 3)
    tr = np.asarray(transl, dtype=np.float64).reshape(-1, 3)
    rest = np.zeros((NUM_JOINTS, 3))
    rest[0] = np.mean(J[:, 0] - tr, axis=0)
    for i, p in enumerate(PARENTS):
        if p >= 0:
            bone = np.einsum("tji,tj->ti", R[:, p], J[:, i] - J[:, p])
            rest[i] = rest[p] + bone.mean(axis=0)
    return rest


def change_world(global_orient, transl, pelvis_rest, rotation, translation=None):
    """Re-express SMPL root parameters in another world frame: ``x_new = rotation @ x + translation``.

    ``global_orient`` (..., 3) axis-angle, ``transl`` (..., 3) m, ``pelvis_rest`` (3,) the rest pelvis
    joint of the body model (SMPL rotates about it, so the translation changes with the rotation).
    Returns ``(global_orient_new, transl_new)``; FK of the new parameters equals the old FK mapped by
    the transform, joints and vertices alike.
    """
    xp = xp_of(global_orient, transl)
    Rw = xp.asarray(rotation, dtype=transl.dtype)
    t = xp.zeros(3, dtype=transl.dtype) if translation is None else xp.asarray(translation, dtype=transl.dtype)
    go = rot.mat_to_axis_angle(Rw @ rot.axis_angle_to_mat(global_orient))
    p = xp.asarray(pelvis_rest, dtype=transl.dtype)
    tr = ((p + transl) @ Rw.T) + t - p
    return go, tr
