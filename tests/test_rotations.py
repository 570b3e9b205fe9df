"""Correctness of pmx.rotations: round trips, edge angles (0 and pi), products, slerp, yaw, gravity.

Reference values are computed independently of pmx (Rodrigues' formula for matrices, explicit
half-angle quaternions) so a wrong convention in pmx shows up as a failure, not a self-consistency.
numpy cases run in float64 with tight tolerances; jax cases run in jax's default float32.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pmx import rotations as R

N = 500
RNG_SEED = 1234


def _rng(offset=0):
    return np.random.default_rng(RNG_SEED + offset)


def random_axes(rng, n):
    a = rng.normal(size=(n, 3))
    return a / np.linalg.norm(a, axis=-1, keepdims=True)


def random_quats(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def random_axis_angles(rng, n, max_angle=math.pi - 1e-3):
    return random_axes(rng, n) * rng.uniform(0.0, max_angle, size=(n, 1))


def rodrigues(aa):
    """Independent reference: R = I + sin(t) K + (1 - cos(t)) K^2, K the cross matrix of the axis."""
    aa = np.asarray(aa, dtype=np.float64)
    t = np.linalg.norm(aa, axis=-1)[..., None, None]
    n = aa / np.maximum(np.linalg.norm(aa, axis=-1, keepdims=True), 1e-300)
    x, y, z = n[..., 0], n[..., 1], n[..., 2]
    o = np.zeros_like(x)
    K = np.stack([np.stack([o, -z, y], -1), np.stack([z, o, -x], -1), np.stack([-y, x, o], -1)], -2)
    eye = np.broadcast_to(np.eye(3), K.shape)
    return eye + np.sin(t) * K + (1.0 - np.cos(t)) * (K @ K)


def half_angle_quat(axis, angle):
    """Independent reference quaternion (w, x, y, z) = (cos(t/2), sin(t/2) n)."""
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    angle = np.asarray(angle, dtype=np.float64)[..., None]
    return np.concatenate([np.cos(angle / 2), np.sin(angle / 2) * axis], axis=-1)


def assert_orthonormal(m, atol=1e-12):
    m = np.asarray(m, dtype=np.float64)
    eye = np.broadcast_to(np.eye(3), m.shape)
    np.testing.assert_allclose(np.swapaxes(m, -1, -2) @ m, eye, atol=atol)
    np.testing.assert_allclose(np.linalg.det(m), 1.0, atol=atol)


def assert_same_rotation(q_a, q_b, atol):
    """q and -q are the same rotation: compare |<q_a, q_b>| with 1."""
    dot = np.abs(np.sum(np.asarray(q_a, np.float64) * np.asarray(q_b, np.float64), axis=-1))
    np.testing.assert_allclose(dot, 1.0, atol=atol)


# ------------------------------------------------------------------------------------------------
# Round trips on random batches (numpy, float64)
# ------------------------------------------------------------------------------------------------

def test_axis_angle_to_quat_matches_half_angle_formula():
    aa = random_axis_angles(_rng(), N)
    angle = np.linalg.norm(aa, axis=-1)
    np.testing.assert_allclose(R.axis_angle_to_quat(aa), half_angle_quat(aa, angle), atol=1e-14)


def test_quat_to_mat_matches_rodrigues():
    aa = random_axis_angles(_rng(1), N)
    np.testing.assert_allclose(R.quat_to_mat(R.axis_angle_to_quat(aa)), rodrigues(aa), atol=1e-13)
    np.testing.assert_allclose(R.axis_angle_to_mat(aa), rodrigues(aa), atol=1e-13)


def test_axis_angle_quat_round_trip():
    aa = random_axis_angles(_rng(2), N)
    np.testing.assert_allclose(R.quat_to_axis_angle(R.axis_angle_to_quat(aa)), aa, atol=1e-12)


def test_quat_axis_angle_round_trip_any_sign():
    q = random_quats(_rng(3), N)  # half of them have w < 0
    back = R.axis_angle_to_quat(R.quat_to_axis_angle(q))
    np.testing.assert_allclose(back, R.quat_canonical(q), atol=1e-12)
    assert np.all(np.linalg.norm(R.quat_to_axis_angle(q), axis=-1) <= math.pi + 1e-12)


def test_quat_mat_round_trip():
    q = random_quats(_rng(4), N)
    m = R.quat_to_mat(q)
    assert_orthonormal(m)
    back = R.mat_to_quat(m)
    assert np.all(back[..., 0] >= 0)
    np.testing.assert_allclose(back, R.quat_canonical(q), atol=1e-12)


def test_mat_axis_angle_round_trip():
    aa = random_axis_angles(_rng(5), N)
    np.testing.assert_allclose(R.mat_to_axis_angle(rodrigues(aa)), aa, atol=1e-11)


def test_6d_round_trip_and_columns():
    q = random_quats(_rng(6), N)
    m = R.quat_to_mat(q)
    d6 = R.mat_to_6d(m)
    assert d6.shape == (N, 6)
    np.testing.assert_array_equal(d6[:, :3], m[:, :, 0])
    np.testing.assert_array_equal(d6[:, 3:], m[:, :, 1])
    np.testing.assert_allclose(R.quat_to_6d(q), d6, atol=0)
    np.testing.assert_allclose(R.sixd_to_mat(d6), m, atol=1e-12)


def test_6d_gram_schmidt_of_unnormalised_input():
    rng = _rng(7)
    m = R.quat_to_mat(random_quats(rng, N))
    # Scale both columns and tilt the second one towards the first: Gram-Schmidt must undo it.
    a1 = m[:, :, 0] * rng.uniform(0.5, 3.0, size=(N, 1))
    a2 = m[:, :, 1] * rng.uniform(0.5, 3.0, size=(N, 1)) + 0.7 * m[:, :, 0]
    out = R.sixd_to_mat(np.concatenate([a1, a2], axis=-1))
    assert_orthonormal(out)
    np.testing.assert_allclose(out, m, atol=1e-12)


# ------------------------------------------------------------------------------------------------
# Stability near angle 0 and near pi
# ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("angle", [1e-9, 1e-4])
def test_small_angles(angle):
    axes = random_axes(_rng(8), 64)
    aa = axes * angle
    q = R.axis_angle_to_quat(aa)
    np.testing.assert_allclose(q, half_angle_quat(axes, np.full(64, angle)), rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-15)
    # Relative precision of the recovered rotation vector (absolute 1e-6 of the angle itself).
    np.testing.assert_allclose(R.quat_to_axis_angle(q), aa, rtol=0, atol=1e-7 * angle)
    m = R.axis_angle_to_mat(aa)
    assert_orthonormal(m)
    np.testing.assert_allclose(m, rodrigues(aa), atol=1e-15)
    np.testing.assert_allclose(R.mat_to_axis_angle(m), aa, rtol=0, atol=1e-6 * angle)
    np.testing.assert_allclose(R.sixd_to_mat(R.mat_to_6d(m)), m, atol=1e-15)
    assert np.all(np.isfinite(R.angular_velocity_from_quats(q, q, 0.02)))


def test_zero_rotation_exact():
    zero = np.zeros((2, 3))
    np.testing.assert_array_equal(R.axis_angle_to_quat(zero), [[1, 0, 0, 0]] * 2)
    np.testing.assert_array_equal(R.quat_to_axis_angle(np.array([1.0, 0, 0, 0])), [0, 0, 0])
    np.testing.assert_array_equal(R.mat_to_quat(np.eye(3)), [1, 0, 0, 0])


def _near_pi_cases():
    rng = _rng(9)
    axes = [np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0]), random_axes(rng, 1)[0]]
    cases = [(f"pi_{name}", ax, math.pi) for name, ax in zip("xyzr", axes)]
    cases += [(f"pi-1e-6_{i}", ax, math.pi - 1e-6) for i, ax in enumerate(random_axes(rng, 8))]
    return cases


@pytest.mark.parametrize("name,axis,angle", _near_pi_cases(), ids=[c[0] for c in _near_pi_cases()])
def test_near_pi(name, axis, angle):
    aa = axis * angle
    m = R.axis_angle_to_mat(aa)
    assert_orthonormal(m)
    np.testing.assert_allclose(m, rodrigues(aa), atol=1e-14)
    q = R.mat_to_quat(m)
    np.testing.assert_allclose(np.linalg.norm(q), 1.0, atol=1e-15)
    np.testing.assert_allclose(R.quat_to_mat(q), m, atol=1e-14)
    assert_same_rotation(q, half_angle_quat(axis, angle), atol=1e-14)
    np.testing.assert_allclose(R.quat_angle(q), angle, atol=1e-12)
    back = R.mat_to_axis_angle(m)
    np.testing.assert_allclose(np.linalg.norm(back), angle, atol=1e-12)
    if angle == math.pi:
        # +pi n and -pi n are the same rotation; either is a correct answer.
        sign = np.sign(np.dot(back, aa))
        np.testing.assert_allclose(sign * back, aa, atol=1e-12)
    else:
        np.testing.assert_allclose(back, aa, atol=1e-9)
    np.testing.assert_allclose(R.sixd_to_mat(R.mat_to_6d(m)), m, atol=1e-14)


def test_pi_about_axes_hand_values():
    # 180 deg about x: diag(1, -1, -1), quaternion (0, 1, 0, 0).
    for i in range(3):
        m = -np.eye(3)
        m[i, i] = 1.0
        expected = np.zeros(4)
        expected[1 + i] = 1.0
        np.testing.assert_allclose(R.axis_angle_to_mat(np.eye(3)[i] * math.pi), m, atol=1e-15)
        assert_same_rotation(R.mat_to_quat(m), expected, atol=1e-15)


# ------------------------------------------------------------------------------------------------
# Products and rotation of vectors
# ------------------------------------------------------------------------------------------------

def test_quat_mul_matches_matrix_product():
    rng = _rng(10)
    a, b = random_quats(rng, N), random_quats(rng, N)
    np.testing.assert_allclose(R.quat_to_mat(R.quat_mul(a, b)), R.quat_to_mat(a) @ R.quat_to_mat(b),
                               atol=1e-13)
    # q * q^-1 = identity.
    np.testing.assert_allclose(R.quat_mul(a, R.quat_conj(a)), np.tile([1.0, 0, 0, 0], (N, 1)), atol=1e-15)


def test_quat_mul_hand_value():
    # 90 deg about z then 90 deg about x (b applied first): i * k = -j in Hamilton's algebra.
    qz = half_angle_quat([0, 0, 1], math.pi / 2)
    qx = half_angle_quat([1, 0, 0], math.pi / 2)
    np.testing.assert_allclose(R.quat_mul(np.array([0.0, 1, 0, 0]), np.array([0.0, 0, 0, 1])),
                               [0, 0, -1, 0], atol=0)
    # Rotating e_y: first about z gives -e_x, then about x leaves -e_x.
    v = R.quat_rotate(R.quat_mul(qx, qz), np.array([0.0, 1, 0]))
    np.testing.assert_allclose(v, [-1, 0, 0], atol=1e-15)


def test_quat_rotate_matches_matrix_vector():
    rng = _rng(11)
    q = random_quats(rng, N)
    v = rng.normal(size=(N, 3))
    m = R.quat_to_mat(q)
    np.testing.assert_allclose(R.quat_rotate(q, v), np.einsum("nij,nj->ni", m, v), atol=1e-13)
    np.testing.assert_allclose(R.quat_rotate_inv(q, v), np.einsum("nji,nj->ni", m, v), atol=1e-13)
    # Broadcast: one quaternion, many vectors.
    np.testing.assert_allclose(R.quat_rotate(q[0], v), v @ m[0].T, atol=1e-13)


def test_quat_error_angle():
    rng = _rng(12)
    a = random_quats(rng, N)
    aa = random_axis_angles(rng, N)
    b = R.quat_mul(a, R.axis_angle_to_quat(aa))
    np.testing.assert_allclose(R.quat_error_angle(a, b), np.linalg.norm(aa, axis=-1), atol=1e-7)
    np.testing.assert_allclose(R.quat_error_angle(a, -b), np.linalg.norm(aa, axis=-1), atol=1e-7)


def test_xyzw_wxyz():
    q = random_quats(_rng(13), 7)
    xyzw = R.wxyz_to_xyzw(q)
    np.testing.assert_array_equal(xyzw, q[:, [1, 2, 3, 0]])
    np.testing.assert_array_equal(R.xyzw_to_wxyz(xyzw), q)


# ------------------------------------------------------------------------------------------------
# Slerp
# ------------------------------------------------------------------------------------------------

def test_slerp_endpoints():
    rng = _rng(14)
    q0, q1 = random_quats(rng, N), random_quats(rng, N)
    np.testing.assert_allclose(R.quat_slerp(q0, q1, 0.0), q0, atol=1e-12)
    # At t = 1 the result is q1 or -q1 (shortest arc flips the sign of q1 when <q0, q1> < 0).
    assert_same_rotation(R.quat_slerp(q0, q1, 1.0), q1, atol=1e-12)


def test_slerp_known_midpoint():
    q0 = np.array([1.0, 0, 0, 0])
    q1 = half_angle_quat([0, 0, 1], math.pi / 2)
    np.testing.assert_allclose(R.quat_slerp(q0, q1, 0.5), half_angle_quat([0, 0, 1], math.pi / 4),
                               atol=1e-15)
    np.testing.assert_allclose(R.quat_slerp(q0, q1, 0.25), half_angle_quat([0, 0, 1], math.pi / 8),
                               atol=1e-15)
    # Batched t against one pair broadcast over the batch.
    t = np.linspace(0.0, 1.0, 11)
    out = R.quat_slerp(np.tile(q0, (11, 1)), np.tile(q1, (11, 1)), t)
    np.testing.assert_allclose(out, half_angle_quat(np.tile([0.0, 0, 1], (11, 1)), t * math.pi / 2),
                               atol=1e-15)


def test_slerp_shortest_arc():
    q0 = np.array([1.0, 0, 0, 0])
    q1 = -half_angle_quat([0, 0, 1], math.pi / 2)  # same 90 deg rotation, opposite hemisphere
    mid = R.quat_slerp(q0, q1, 0.5)
    # The short way is 45 deg about +z; the long way would be 135 deg.
    assert_same_rotation(mid, half_angle_quat([0, 0, 1], math.pi / 4), atol=1e-15)
    np.testing.assert_allclose(R.quat_error_angle(q0, mid), math.pi / 4, atol=1e-12)


def test_slerp_constant_speed_random_pairs():
    rng = _rng(15)
    q0, q1 = random_quats(rng, N), random_quats(rng, N)
    t = rng.uniform(0.0, 1.0, size=N)
    total = R.quat_error_angle(q0, q1)
    out = R.quat_slerp(q0, q1, t)
    np.testing.assert_allclose(np.linalg.norm(out, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(R.quat_error_angle(q0, out), t * total, atol=1e-9)
    np.testing.assert_allclose(R.quat_error_angle(out, q1), (1 - t) * total, atol=1e-9)


def test_slerp_nearly_equal_quats():
    # Within the linear branch (angle 0.01 rad between them): midpoint at 0.005 rad.
    q0 = np.array([1.0, 0, 0, 0])
    q1 = half_angle_quat([1, 0, 0], 0.01)
    mid = R.quat_slerp(q0, q1, 0.5)
    np.testing.assert_allclose(R.quat_angle(mid), 0.005, atol=1e-9)
    np.testing.assert_allclose(R.quat_slerp(q0, q0, 0.3), q0, atol=0)


# ------------------------------------------------------------------------------------------------
# Heading, gravity, angular velocity
# ------------------------------------------------------------------------------------------------

def test_yaw_quat_of_pure_yaw_is_itself():
    yaw = _rng(16).uniform(-math.pi + 1e-3, math.pi - 1e-3, size=N)
    q = half_angle_quat(np.tile([0.0, 0, 1], (N, 1)), yaw)
    assert_same_rotation(R.yaw_quat(q), q, atol=1e-12)
    assert_same_rotation(R.yaw_quat(-q), q, atol=1e-12)


@pytest.mark.parametrize("axis", [[0.0, 1, 0], [1.0, 0, 0]], ids=["pitch", "roll"])
def test_yaw_quat_of_pure_tilt_is_identity(axis):
    angle = _rng(17).uniform(-math.pi / 2 + 0.05, math.pi / 2 - 0.05, size=N)
    q = half_angle_quat(np.tile(axis, (N, 1)), angle)
    assert_same_rotation(R.yaw_quat(q), np.tile([1.0, 0, 0, 0], (N, 1)), atol=1e-12)


def test_yaw_quat_extracts_heading_of_zyx():
    rng = _rng(18)
    yaw = rng.uniform(-3.0, 3.0, size=N)
    pitch = rng.uniform(-1.2, 1.2, size=N)
    roll = rng.uniform(-3.0, 3.0, size=N)
    qz = half_angle_quat(np.tile([0.0, 0, 1], (N, 1)), yaw)
    qy = half_angle_quat(np.tile([0.0, 1, 0], (N, 1)), pitch)
    qx = half_angle_quat(np.tile([1.0, 0, 0], (N, 1)), roll)
    q = R.quat_mul(qz, R.quat_mul(qy, qx))
    assert_same_rotation(R.yaw_quat(q), qz, atol=1e-12)


def test_gravity_in_frame():
    np.testing.assert_array_equal(R.gravity_in_frame(np.array([1.0, 0, 0, 0])), [0, 0, -1])
    q = random_quats(_rng(19), N)
    g = R.gravity_in_frame(q)
    assert g.shape == (N, 3)
    # Gravity in the body frame is R^T (0, 0, -1) = minus the third row of R.
    np.testing.assert_allclose(g, -R.quat_to_mat(q)[:, 2, :], atol=1e-13)
    # Pitched 90 deg nose down (about +y): gravity points along the body's +x.
    np.testing.assert_allclose(R.gravity_in_frame(half_angle_quat([0, 1, 0], math.pi / 2)), [1, 0, 0],
                               atol=1e-15)


def test_angular_velocity_of_constant_rate():
    rng = _rng(20)
    dt = 0.02
    omega = random_axes(rng, 1)[0] * 3.0  # 3 rad/s about a random axis
    base = random_quats(rng, 1)[0]
    t = np.arange(50) * dt
    # World-frame constant rate: q(t) = exp(omega t) * q_base.
    q = R.quat_mul(R.axis_angle_to_quat(omega[None] * t[:, None]), np.tile(base, (50, 1)))
    w = R.angular_velocity_from_quats(q[:-1], q[1:], dt)
    np.testing.assert_allclose(w, np.tile(omega, (49, 1)), atol=1e-10)
    # Random rates and orientations, one step each (|omega| dt < pi).
    omegas = random_axes(rng, N) * rng.uniform(0.0, 100.0, size=(N, 1))
    q0 = random_quats(rng, N)
    q1 = R.quat_mul(R.axis_angle_to_quat(omegas * dt), q0)
    np.testing.assert_allclose(R.angular_velocity_from_quats(q0, q1, dt), omegas, atol=1e-9)
    np.testing.assert_allclose(R.angular_velocity_from_quats(q0, -q1, dt), omegas, atol=1e-9)


# ------------------------------------------------------------------------------------------------
# Array kinds: numpy in -> numpy out, jax in -> jax out, jit and vmap
# ------------------------------------------------------------------------------------------------

def _calls(q, q2, aa, v, m, d6):
    return {
        "quat_normalize": lambda: R.quat_normalize(q), "quat_conj": lambda: R.quat_conj(q),
        "quat_mul": lambda: R.quat_mul(q, q2), "quat_rotate": lambda: R.quat_rotate(q, v),
        "quat_rotate_inv": lambda: R.quat_rotate_inv(q, v), "quat_canonical": lambda: R.quat_canonical(q),
        "quat_angle": lambda: R.quat_angle(q), "quat_error_angle": lambda: R.quat_error_angle(q, q2),
        "axis_angle_to_quat": lambda: R.axis_angle_to_quat(aa),
        "quat_to_axis_angle": lambda: R.quat_to_axis_angle(q), "quat_to_mat": lambda: R.quat_to_mat(q),
        "mat_to_quat": lambda: R.mat_to_quat(m), "axis_angle_to_mat": lambda: R.axis_angle_to_mat(aa),
        "mat_to_axis_angle": lambda: R.mat_to_axis_angle(m), "mat_to_6d": lambda: R.mat_to_6d(m),
        "sixd_to_mat": lambda: R.sixd_to_mat(d6), "quat_to_6d": lambda: R.quat_to_6d(q),
        "quat_slerp": lambda: R.quat_slerp(q, q2, 0.3), "yaw_quat": lambda: R.yaw_quat(q),
        "gravity_in_frame": lambda: R.gravity_in_frame(q), "xyzw_to_wxyz": lambda: R.xyzw_to_wxyz(q),
        "wxyz_to_xyzw": lambda: R.wxyz_to_xyzw(q),
        "angular_velocity_from_quats": lambda: R.angular_velocity_from_quats(q, q2, 0.02),
    }


def _inputs(n=16):
    rng = _rng(21)
    q, q2 = random_quats(rng, n), random_quats(rng, n)
    aa = random_axis_angles(rng, n)
    v = rng.normal(size=(n, 3))
    m = rodrigues(aa)
    return q, q2, aa, v, m, R.mat_to_6d(m)


def test_numpy_in_numpy_out():
    for name, call in _calls(*_inputs()).items():
        out = call()
        assert isinstance(out, np.ndarray), f"{name} returned {type(out)}"


def test_jax_in_jax_out_and_matches_numpy():
    np_in = _inputs()
    np_out = {k: c() for k, c in _calls(*np_in).items()}
    jx_in = [jnp.asarray(a, dtype=jnp.float32) for a in np_in]
    for name, call in _calls(*jx_in).items():
        out = call()
        assert isinstance(out, jax.Array), f"{name} returned {type(out)}"
        assert out.dtype == jnp.float32
        ref = np_out[name]
        if name in ("mat_to_quat", "quat_canonical"):
            # w >= 0 makes the sign unique except at w ~ 0; compare as rotations.
            assert_same_rotation(out, ref, atol=1e-5)
        else:
            np.testing.assert_allclose(np.asarray(out), ref, atol=2e-5, err_msg=name)


def test_jax_round_trips_float32():
    rng = _rng(22)
    aa = jnp.asarray(random_axis_angles(rng, N, max_angle=3.0), dtype=jnp.float32)
    q = R.axis_angle_to_quat(aa)
    m = R.quat_to_mat(q)
    assert_orthonormal(m, atol=2e-6)
    np.testing.assert_allclose(R.quat_to_axis_angle(q), aa, atol=2e-5)
    np.testing.assert_allclose(R.mat_to_axis_angle(m), aa, atol=5e-5)
    assert_same_rotation(R.mat_to_quat(m), q, atol=1e-6)
    np.testing.assert_allclose(R.sixd_to_mat(R.mat_to_6d(m)), m, atol=1e-6)
    # Edge angles in float32: tiny and exactly pi.
    tiny = jnp.asarray([[1e-9, 0.0, 0.0], [0.0, 1e-4, 0.0]], dtype=jnp.float32)
    np.testing.assert_allclose(R.quat_to_axis_angle(R.axis_angle_to_quat(tiny)), tiny, rtol=1e-5, atol=0)
    m_pi = R.axis_angle_to_mat(jnp.asarray([0.0, 0.0, math.pi], dtype=jnp.float32))
    np.testing.assert_allclose(m_pi, np.diag([-1.0, -1.0, 1.0]), atol=1e-6)
    np.testing.assert_allclose(jnp.abs(R.mat_to_axis_angle(m_pi)), [0, 0, math.pi], atol=1e-5)


def test_jit_and_vmap():
    """One small jit: unbatched (4,)/(3,) inputs vmapped over a batch, against the numpy batch."""
    rng = _rng(23)
    q0, q1 = random_quats(rng, 8), random_quats(rng, 8)
    aa = random_axis_angles(rng, 8)
    v = rng.normal(size=(8, 3))
    t = rng.uniform(size=8)

    def one(q0, q1, aa, v, t):
        m = R.axis_angle_to_mat(aa)
        return (R.quat_rotate(q0, v), R.mat_to_quat(m), R.quat_slerp(q0, q1, t), R.gravity_in_frame(q0),
                R.sixd_to_mat(R.mat_to_6d(m)), R.quat_to_axis_angle(R.quat_mul(q0, q1)))

    f = jax.jit(jax.vmap(one))
    out = f(*(jnp.asarray(a, dtype=jnp.float32) for a in (q0, q1, aa, v, t)))
    ref = (np.einsum("nij,nj->ni", R.quat_to_mat(q0), v), R.mat_to_quat(rodrigues(aa)),
           R.quat_slerp(q0, q1, t), -R.quat_to_mat(q0)[:, 2, :], rodrigues(aa),
           R.quat_to_axis_angle(R.quat_mul(q0, q1)))
    for got, want in zip(out, ref):
        assert isinstance(got, jax.Array)
        assert got.shape == want.shape
        np.testing.assert_allclose(np.asarray(got), want, atol=5e-5)


def test_rotation_between_vectors_maps_direction_parallel_and_antiparallel():
    rng = _rng(31)
    a = rng.normal(size=(50, 3))
    b = rng.normal(size=(50, 3))
    b[0] = -3.0 * a[0]          # antiparallel
    b[1] = 2.0 * a[1]           # parallel
    m = R.rotation_between_vectors(a, b)
    assert_orthonormal(m, atol=1e-10)
    got = np.einsum("nij,nj->ni", m, a / np.linalg.norm(a, axis=-1, keepdims=True))
    np.testing.assert_allclose(got, b / np.linalg.norm(b, axis=-1, keepdims=True), atol=1e-10)
    np.testing.assert_allclose(m[1], np.eye(3), atol=1e-10)
    # Smallest rotation: its angle equals the angle between the vectors.
    cosang = np.sum(a * b, -1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
    np.testing.assert_allclose((np.trace(m, axis1=-2, axis2=-1) - 1) / 2, cosang, atol=1e-9)


def test_rotation_fit_recovers_a_known_rotation_without_reflection():
    rng = _rng(32)
    truth = rodrigues(random_axis_angles(rng, 6))
    src = rng.normal(size=(6, 7, 3))
    dst = np.einsum("bij,bnj->bni", truth, src)
    np.testing.assert_allclose(R.rotation_fit(src, dst), truth, atol=1e-10)
    # A mirrored target must still give a proper rotation (det +1).
    fit = R.rotation_fit(src, dst * np.array([1.0, 1.0, -1.0]))
    np.testing.assert_allclose(np.linalg.det(fit), 1.0, atol=1e-10)


def test_euler_to_mat_is_intrinsic_in_channel_order():
    a = np.array([0.3, -0.7, 1.1])
    rx = rodrigues(np.array([a[1], 0, 0]))
    ry = rodrigues(np.array([0, a[2], 0]))
    rz = rodrigues(np.array([0, 0, a[0]]))
    np.testing.assert_allclose(R.euler_to_mat(a, "ZXY"), rz @ rx @ ry, atol=1e-12)
    np.testing.assert_allclose(R.euler_to_mat(a[[2, 1, 0]], "YXZ"), ry @ rx @ rz, atol=1e-12)


def test_axis_angle_gradients_are_finite_at_zero_rotation():
    """jax gradients through the axis-angle conversions at exactly the identity (the estimator and
    any pose loss differentiate through them): finite, and equal to the closed form there
    (d R(aa) / d aa at 0 is the cross-product matrix of the basis vectors)."""
    import jax
    import jax.numpy as jnp

    from pmx import rotations as R

    zero = jnp.zeros(3)
    jac = jax.jacfwd(R.axis_angle_to_mat)(zero)          # (3, 3, 3): dR_ij / d aa_k
    assert np.all(np.isfinite(np.asarray(jac)))
    for k in range(3):
        e = np.zeros(3)
        e[k] = 1.0
        skew = np.array([[0, -e[2], e[1]], [e[2], 0, -e[0]], [-e[1], e[0], 0]])
        np.testing.assert_allclose(np.asarray(jac[..., k]), skew, atol=1e-6)
    g = jax.grad(lambda q: jnp.sum(R.quat_to_axis_angle(q) ** 2))(jnp.array([1.0, 0.0, 0.0, 0.0]))
    assert np.all(np.isfinite(np.asarray(g)))
    g = jax.grad(lambda m: jnp.sum(R.mat_to_axis_angle(m)))(jnp.eye(3))
    assert np.all(np.isfinite(np.asarray(g)))
    # values unchanged just off zero
    aa = np.array([1e-7, -2e-7, 3e-7])
    np.testing.assert_allclose(R.quat_to_axis_angle(R.axis_angle_to_quat(aa)), aa, rtol=1e-6, atol=1e-15)
