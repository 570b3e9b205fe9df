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
    """Rotation vectors to unit quaternions; values and jax gradients are finite at zero."""
    xp = xp_of(aa)
    sq = xp.sum(aa * aa, axis=-1, keepdims=True)
    small = sq < 1e-12
    # sqrt and division only on the safe branch, so jax's gradient is finite at exactly zero;
    # near zero, the Taylor series of cos(a/2) and sin(a/2)/a.
    angle = xp.sqrt(xp.where(small, 1.0, sq))
    w = xp.where(small, 1.0 - sq / 8.0, xp.cos(0.5 * angle))
    k = xp.where(small, 0.5 - sq / 48.0, xp.sin(0.5 * angle) / angle)
    return xp.concatenate([w, aa * k], axis=-1)


def quat_to_axis_angle(q):
    """Unit quaternions to rotation vectors (angle in [0, pi]); gradients finite at the identity."""
    xp = xp_of(q)
    q = quat_canonical(q)
    v = q[..., 1:]
    sq = xp.sum(v * v, axis=-1, keepdims=True)
    small = sq < 1e-12
    s = xp.sqrt(xp.where(small, 1.0, sq))
    angle = 2.0 * xp.arctan2(s, q[..., :1])
    k = xp.where(small, 2.0 / xp.maximum(q[..., :1], _EPS), angle / s)
    return v * k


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


def rotation_between_vectors(a, b):
    """Smallest rotation matrix (..., 3, 3) taking the direction of ``a`` onto that of ``b`` (..., 3).

    Antiparallel inputs get a half turn about an axis perpendicular to ``a``; zero vectors give the
    identity.
    """
    xp = xp_of(a, b)
    a = a / xp.maximum(xp.linalg.norm(a, axis=-1, keepdims=True), _EPS)
    b = b / xp.maximum(xp.linalg.norm(b, axis=-1, keepdims=True), _EPS)
    axis = xp.cross(a, b)
    s = xp.linalg.norm(axis, axis=-1, keepdims=True)
    c = xp.sum(a * b, axis=-1, keepdims=True)
    # A perpendicular of a for the antiparallel case: cross with the least-aligned basis vector.
    ex = xp.zeros_like(a) + xp.asarray([1.0, 0.0, 0.0], dtype=a.dtype)
    ey = xp.zeros_like(a) + xp.asarray([0.0, 1.0, 0.0], dtype=a.dtype)
    helper = xp.where(xp.abs(a[..., :1]) < 0.9, ex, ey)
    perp = xp.cross(a, helper)
    perp = perp / xp.maximum(xp.linalg.norm(perp, axis=-1, keepdims=True), _EPS)
    anti = (s < 1e-9) & (c < 0)
    unit_axis = xp.where(anti, perp, axis / xp.maximum(s, _EPS))
    angle = xp.arctan2(s, c)
    angle = xp.where(anti, xp.pi, angle)
    return axis_angle_to_mat(unit_axis * angle)


def rotation_fit(src, dst, weights=None):
    """Rotation (..., 3, 3) best mapping point sets ``src`` onto ``dst`` (..., N, 3) (Kabsch, no reflection).

    Minimises ``sum_n w_n |R src_n - dst_n|^2`` about the origin (centre the points first if needed).
    """
    xp = xp_of(src, dst)
    if weights is not None:
        src = src * xp.asarray(weights)[..., None]
    h = xp.swapaxes(src, -1, -2) @ dst                  # (..., 3, 3) = sum_n src_n dst_n^T
    u, _, vt = xp.linalg.svd(h)
    v = xp.swapaxes(vt, -1, -2)
    d = xp.sign(xp.linalg.det(v @ xp.swapaxes(u, -1, -2)))
    d = xp.where(d == 0, 1.0, d)
    ones = xp.ones_like(d)
    fix = xp.stack([ones, ones, d], axis=-1)
    return (v * fix[..., None, :]) @ xp.swapaxes(u, -1, -2)


def euler_to_mat(angles, order: str):
    """Intrinsic Euler angles (..., 3) in radians, applied in ``order`` (e.g. "ZXY" = Rz @ Rx @ Ry).

    This is the BVH convention: the channel list ``Zrotation Xrotation Yrotation`` gives
    ``R = Rz(a0) @ Rx(a1) @ Ry(a2)``.
    """
    xp = xp_of(angles)
    order = order.upper()
    if len(order) != 3 or not set(order) <= set("XYZ"):
        raise ValueError(f"Euler order {order!r} must be three of X, Y, Z")
    basis = {"X": [1.0, 0.0, 0.0], "Y": [0.0, 1.0, 0.0], "Z": [0.0, 0.0, 1.0]}
    out = None
    for k, ax in enumerate(order):
        m = axis_angle_to_mat(angles[..., k:k + 1] * xp.asarray(basis[ax], dtype=angles.dtype))
        out = m if out is None else out @ m
    return out
