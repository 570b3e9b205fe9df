"""The one rotation module of pmx.

Conventions: quaternions are ``(w, x, y, z)`` (MuJoCo, BeyondMimic npz), unit, batched over leading
axes; matrices act on column vectors; axis-angle is a rotation vector (axis times angle); the 6D
representation is the first two columns of the matrix, concatenated ``[c0, c1]`` (Zhou et al.).
Every function takes numpy or jax arrays and returns the same kind (see ``pmx.xp``), so it runs
inside ``jit``/``vmap`` and in plain numpy code alike.
"""

from __future__ import annotations

from pmx.xp import xp_of

_EPS = 1e-8


def quat_normalize(q):
    xp = xp_of(q)
    return q / xp.maximum(xp.linalg.norm(q, axis=-1, keepdims=True), _EPS)


def quat_conj(q):
    xp = xp_of(q)
    return xp.concatenate([q[..., :1], -q[..., 1:]], axis=-1)


def quat_mul(a, b):
    """Hamilton product ``a * b`` (apply ``b`` first, then ``a``)."""
    xp = xp_of(a, b)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return xp.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ], axis=-1)


def quat_rotate(q, v):
    """Rotate vectors ``v`` (..., 3) by unit quaternions ``q`` (..., 4)."""
    xp = xp_of(q, v)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * xp.cross(u, v)
    return v + w * t + xp.cross(u, t)


def quat_rotate_inv(q, v):
    return quat_rotate(quat_conj(q), v)


def quat_canonical(q):
    """The representative with ``w >= 0`` (q and -q are the same rotation)."""
    xp = xp_of(q)
    return xp.where(q[..., :1] < 0, -q, q)


def quat_angle(q):
    """Rotation angle in [0, pi] of unit quaternions."""
    xp = xp_of(q)
    s = xp.linalg.norm(q[..., 1:], axis=-1)
    return 2.0 * xp.arctan2(s, xp.abs(q[..., 0]))


def quat_error_angle(a, b):
    """Angle of the rotation between ``a`` and ``b`` (geodesic distance), in [0, pi]."""
    return quat_angle(quat_mul(quat_conj(a), b))


def axis_angle_to_quat(aa):
    xp = xp_of(aa)
    angle = xp.linalg.norm(aa, axis=-1, keepdims=True)
    half = 0.5 * angle
    small = angle < 1e-6
    # sin(half)/angle with its Taylor series near zero (1/2 - angle^2/48).
    safe = xp.where(small, 1.0, angle)
    k = xp.where(small, 0.5 - angle**2 / 48.0, xp.sin(half) / safe)
    return xp.concatenate([xp.cos(half), aa * k], axis=-1)


def quat_to_axis_angle(q):
    xp = xp_of(q)
    q = quat_canonical(q)
    s = xp.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    angle = 2.0 * xp.arctan2(s, q[..., :1])
    small = s < 1e-6
    safe = xp.where(small, 1.0, s)
    k = xp.where(small, 2.0 / xp.maximum(q[..., :1], _EPS), angle / safe)
    return q[..., 1:] * k


def quat_to_mat(q):
    xp = xp_of(q)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return xp.stack([xp.stack(r, axis=-1) for r in rows], axis=-2)


def mat_to_quat(m):
    """Rotation matrices to unit quaternions (w >= 0); stable at every angle, pi included."""
    xp = xp_of(m)
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    tr = m00 + m11 + m22
    # Four candidate solutions (Shepperd); take the one with the largest pivot.
    cands = xp.stack([
        xp.stack([1 + tr, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1),
        xp.stack([m[..., 2, 1] - m[..., 1, 2], 1 + m00 - m11 - m22, m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0]], -1),
        xp.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 0, 1] + m[..., 1, 0], 1 - m00 + m11 - m22, m[..., 1, 2] + m[..., 2, 1]], -1),
        xp.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1], 1 - m00 - m11 + m22], -1),
    ], axis=-2)
    pivots = xp.stack([1 + tr, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    idx = xp.argmax(pivots, axis=-1)
    q = xp.take_along_axis(cands, idx[..., None, None], axis=-2)[..., 0, :]
    return quat_canonical(quat_normalize(q))


def axis_angle_to_mat(aa):
    return quat_to_mat(axis_angle_to_quat(aa))


def mat_to_axis_angle(m):
    return quat_to_axis_angle(mat_to_quat(m))


def mat_to_6d(m):
    xp = xp_of(m)
    return xp.concatenate([m[..., :, 0], m[..., :, 1]], axis=-1)


def sixd_to_mat(d6):
    """Gram-Schmidt of the two columns; the third is their cross product."""
    xp = xp_of(d6)
    a1, a2 = d6[..., :3], d6[..., 3:6]
    b1 = a1 / xp.maximum(xp.linalg.norm(a1, axis=-1, keepdims=True), _EPS)
    a2 = a2 - xp.sum(b1 * a2, axis=-1, keepdims=True) * b1
    b2 = a2 / xp.maximum(xp.linalg.norm(a2, axis=-1, keepdims=True), _EPS)
    b3 = xp.cross(b1, b2)
    return xp.stack([b1, b2, b3], axis=-1)


def quat_to_6d(q):
    return mat_to_6d(quat_to_mat(q))


def quat_slerp(q0, q1, t):
    """Spherical interpolation along the shorter arc; ``t`` broadcasts against (...,)."""
    xp = xp_of(q0, q1, t)
    t = xp.asarray(t)[..., None] if xp.ndim(t) == q0.ndim - 1 else t
    dot = xp.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = xp.where(dot < 0, -q1, q1)
    dot = xp.abs(dot)
    close = dot > 0.9995
    theta = xp.arccos(xp.clip(dot, -1.0, 1.0))
    sin_t = xp.where(close, 1.0, xp.sin(theta))
    w0 = xp.where(close, 1.0 - t, xp.sin((1.0 - t) * theta) / sin_t)
    w1 = xp.where(close, t, xp.sin(t * theta) / sin_t)
    return quat_normalize(w0 * q0 + w1 * q1)


def yaw_quat(q):
    """The heading (rotation about world z) part of ``q``."""
    xp = xp_of(q)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    yaw = xp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    zeros = xp.zeros_like(yaw)
    return xp.stack([xp.cos(yaw / 2), zeros, zeros, xp.sin(yaw / 2)], axis=-1)


def gravity_in_frame(q):
    """World gravity direction (0, 0, -1) expressed in the frame of ``q`` (projected gravity)."""
    xp = xp_of(q)
    g = xp.zeros(q.shape[:-1] + (3,), dtype=q.dtype)
    g = g + xp.asarray([0.0, 0.0, -1.0], dtype=q.dtype)
    return quat_rotate_inv(q, g)


def xyzw_to_wxyz(q):
    xp = xp_of(q)
    return xp.concatenate([q[..., 3:4], q[..., :3]], axis=-1)


def wxyz_to_xyzw(q):
    xp = xp_of(q)
    return xp.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def angular_velocity_from_quats(q0, q1, dt):
    """World-frame angular velocity that takes ``q0`` to ``q1`` in ``dt`` seconds."""
    return quat_to_axis_angle(quat_mul(q1, quat_conj(q0))) / dt
