"""pmx.body: the SMPL skinning on a small random model file, the chumpy-free .pkl loader, the built-in
skeleton, sole points, CoM, and the FK helpers (rest recovery, change of world frame)."""

from __future__ import annotations

import pickle
import sys
import types

import numpy as np
import pytest
import scipy.sparse

from pmx import rotations as R
from pmx.body import feet, kinematics, mass, skeleton
from pmx.body.model import BodyModel
from pmx.body.smpl_tree import NUM_JOINTS, PARENTS, SMPL_TO_ZUP

V, NB = 50, 10


def random_model_arrays(seed=0):
    rng = np.random.default_rng(seed)
    v = rng.normal(scale=0.3, size=(V, 3))
    w = rng.uniform(size=(V, NUM_JOINTS)) ** 4
    w /= w.sum(1, keepdims=True)
    jr = rng.uniform(size=(NUM_JOINTS, V))
    jr /= jr.sum(1, keepdims=True)
    kt = np.stack([np.array(PARENTS), np.arange(NUM_JOINTS)])
    kt[0, 0] = 4294967295 % (2**31)  # the official file stores -1 as a large unsigned value
    return dict(v_template=v, shapedirs=rng.normal(scale=0.02, size=(V, 3, NB)),
                posedirs=rng.normal(scale=0.01, size=(V, 3, 207)), J_regressor=jr, weights=w,
                kintree_table=kt, f=rng.integers(0, V, size=(30, 3)))


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("smpl") / "tiny_smpl.npz"
    arrays = random_model_arrays()
    np.savez(path, **arrays)
    return path, arrays


def reference_lbs(a, go, bp, transl, betas):
    """Per-vertex loop written from the SMPL paper's equations, independent of pmx.body.model."""
    shaped = a["v_template"] + a["shapedirs"] @ betas
    J = a["J_regressor"] @ shaped
    aa = np.concatenate([go[None], bp.reshape(23, 3)])
    Rl = np.stack([R.axis_angle_to_mat(x) for x in aa])
    feat = (Rl[1:] - np.eye(3)).reshape(-1)
    posed = shaped + a["posedirs"] @ feat
    G = [None] * NUM_JOINTS
    for i, p in enumerate(PARENTS):
        local = np.eye(4)
        local[:3, :3] = Rl[i]
        local[:3, 3] = J[i] - (J[p] if p >= 0 else 0)
        G[i] = local if p < 0 else G[p] @ local
    out = np.zeros_like(posed)
    for v in range(V):
        T = sum(a["weights"][v, k] * (G[k] @ np.block([[np.eye(3), -J[k][:, None]], [np.zeros((1, 3)), 1]]))
                for k in range(NUM_JOINTS))
        out[v] = (T @ np.append(posed[v], 1.0))[:3] + transl
    return out


def test_zero_pose_gives_shaped_template_and_regressed_joints(model_file):
    path, a = model_file
    body = BodyModel.from_file(path)
    assert body.has_mesh and body.faces.shape == (30, 3) and body.num_betas == NB
    betas = np.random.default_rng(1).normal(size=NB)
    p = body.forward(np.zeros(3), np.zeros(69), np.zeros(3), betas)
    shaped = a["v_template"] + np.einsum("vcb,b->vc", a["shapedirs"], betas)
    np.testing.assert_allclose(p.vertices, shaped, atol=1e-12)
    np.testing.assert_allclose(p.joints, a["J_regressor"] @ shaped, atol=1e-12)
    np.testing.assert_allclose(body.rest_joints(betas), a["J_regressor"] @ shaped, atol=1e-12)


def test_lbs_matches_an_independent_per_vertex_reference_and_fk(model_file):
    path, a = model_file
    body = BodyModel.from_file(path)
    rng = np.random.default_rng(2)
    go, bp, tr, betas = rng.normal(size=(2, 3)), rng.normal(scale=0.5, size=(2, 69)), rng.normal(size=(2, 3)), rng.normal(size=NB)
    p = body.forward(go, bp, tr, betas)
    for t in range(2):
        np.testing.assert_allclose(p.vertices[t], reference_lbs(a, go[t], bp[t], tr[t], betas), atol=1e-10)
    fk = kinematics.forward_kinematics(go, bp, tr, body.rest_joints(betas))
    np.testing.assert_allclose(p.joints, fk.joints, atol=1e-12)
    np.testing.assert_allclose(p.rotations, fk.rotations, atol=1e-12)


def test_global_rotation_moves_all_vertices_rigidly(model_file):
    path, _ = model_file
    body = BodyModel.from_file(path)
    betas = np.linspace(-1, 1, NB)
    go = np.array([0.3, -1.2, 0.8])
    rest = body.forward(np.zeros(3), np.zeros(69), np.zeros(3), betas)
    moved = body.forward(go, np.zeros(69), np.array([0.1, 0.2, 0.3]), betas)
    j0 = rest.joints[0]
    expect = (rest.vertices - j0) @ R.axis_angle_to_mat(go).T + j0 + [0.1, 0.2, 0.3]
    np.testing.assert_allclose(moved.vertices, expect, atol=1e-12)


def test_forward_is_jittable_and_matches_numpy(model_file):
    import jax
    import jax.numpy as jnp

    path, _ = model_file
    body = BodyModel.from_file(path)
    rng = np.random.default_rng(3)
    go, bp, tr = rng.normal(size=(4, 3)), rng.normal(scale=0.4, size=(4, 69)), rng.normal(size=(4, 3))
    betas = rng.normal(size=NB)
    f = jax.jit(lambda *x: body.forward(*x).vertices)
    got = f(*(jnp.asarray(x, jnp.float32) for x in (go, bp, tr, betas)))
    np.testing.assert_allclose(np.asarray(got), body.forward(go, bp, tr, betas).vertices, atol=2e-5)


def test_official_style_pkl_loads_without_chumpy(tmp_path, model_file):
    _, a = model_file
    fake = types.ModuleType("chumpy.ch")

    class Ch:  # pickles like chumpy's Ch: a class from module chumpy.ch with the array in state["x"]
        pass

    Ch.__module__, Ch.__qualname__ = "chumpy.ch", "Ch"
    fake.Ch = Ch
    sys.modules["chumpy"] = types.ModuleType("chumpy")
    sys.modules["chumpy.ch"] = fake
    try:
        d = {}
        for k in ("v_template", "shapedirs", "posedirs"):
            c = Ch()
            c.x = a[k]
            c.other = "unused"
            d[k] = c
        d["J_regressor"] = scipy.sparse.csc_matrix(a["J_regressor"])
        d.update(weights=a["weights"], kintree_table=a["kintree_table"], f=a["f"], bs_style="lbs")
        path = tmp_path / "SMPL_TEST.pkl"
        path.write_bytes(pickle.dumps(d, protocol=2))
    finally:
        del sys.modules["chumpy"], sys.modules["chumpy.ch"]
    body = BodyModel.from_file(path)
    np.testing.assert_allclose(body.smpl.J_regressor, a["J_regressor"])
    np.testing.assert_allclose(body.smpl.shapedirs, a["shapedirs"])
    np.testing.assert_allclose(body.smpl.posedirs, a["posedirs"])


def test_model_file_errors_name_the_file(tmp_path):
    a = random_model_arrays()
    bad = dict(a)
    del bad["posedirs"]
    p = tmp_path / "missing.npz"
    np.savez(p, **bad)
    with pytest.raises(ValueError, match=r"missing\.npz.*posedirs"):
        BodyModel.from_file(p)
    tree = dict(a)
    tree["kintree_table"] = np.stack([np.zeros(NUM_JOINTS, int), np.arange(NUM_JOINTS)])
    p2 = tmp_path / "tree.npz"
    np.savez(p2, **tree)
    with pytest.raises(ValueError, match=r"tree\.npz.*24-joint tree"):
        BodyModel.from_file(p2)


def test_builtin_scales_with_height_and_ignores_betas():
    b1, b2 = BodyModel.builtin(1.0), BodyModel.builtin(1.8)
    np.testing.assert_allclose(b2.rest_joints(), 1.8 * b1.rest_joints(), atol=1e-12)
    assert not b1.has_mesh and b1.faces is None and b2.height() == 1.8
    rng = np.random.default_rng(4)
    go, bp, tr = rng.normal(size=3), rng.normal(size=69), rng.normal(size=3)
    p = b2.forward(go, bp, tr, betas=rng.normal(size=10))
    assert p.vertices is None
    np.testing.assert_allclose(p.joints, b2.forward(go, bp, tr).joints)


def upright(body):
    go = R.mat_to_axis_angle(SMPL_TO_ZUP)
    return body.forward(go[None], np.zeros((1, 69)), np.zeros((1, 3)))


def test_sole_points_lie_on_the_floor_of_the_rest_pose_and_follow_the_feet():
    H = 1.6
    body = BodyModel.builtin(H)
    p = upright(body)
    sp = feet.sole_points(p.joints, p.rotations, H)[0]       # (2, 5, 3)
    rest0 = body.rest_joints()[0]                              # FK rotates about the rest pelvis
    floor = rest0[2] + skeleton.sole_height_rest(H) - rest0[1]
    np.testing.assert_allclose(sp[..., 2], floor, atol=1e-12)
    heel, toe = sp[:, 0], sp[:, 2]
    np.testing.assert_allclose(toe[:, 0] - heel[:, 0], (0.2 + 0.5 + 0.3) * skeleton.FOOT_LENGTH * H, atol=1e-9)
    assert np.all(sp[0, :, 1] > sp[1, :, 1])                   # left foot at +y (left)
    inner, outer = sp[:, 3], sp[:, 4]
    assert inner[0, 1] < outer[0, 1] and inner[1, 1] > outer[1, 1]
    # Toe flexion moves only the points attached to the toe-base joint.
    bp = np.zeros((1, 23, 3))
    bp[0, 9] = [0.5, 0.0, 0.0]                                 # left_foot is body_pose joint 10 - 1
    q = body.forward(R.mat_to_axis_angle(SMPL_TO_ZUP)[None], bp, np.zeros((1, 3)))
    sq = feet.sole_points(q.joints, q.rotations, H)[0]
    np.testing.assert_allclose(sq[0, [0, 3, 4]], sp[0, [0, 3, 4]], atol=1e-12)
    assert np.linalg.norm(sq[0, 2] - sp[0, 2]) > 0.02


def test_center_of_mass_of_standing_pose_is_between_the_feet_at_about_058_h():
    H = 1.75
    p = upright(BodyModel.builtin(H))
    com = mass.center_of_mass(p.joints)[0]
    rest0 = BodyModel.builtin(H).rest_joints()[0]
    floor = rest0[2] + skeleton.sole_height_rest(H) - rest0[1]
    assert 0.54 * H < com[2] - floor < 0.60 * H   # Winter: about 0.55-0.57 H arms down; T-pose arms raise it
    assert abs(com[1] - p.joints[0, 0, 1]) < 1e-9             # left-right symmetric


def test_rest_from_posed_and_change_world_round_trip(model_file):
    path, _ = model_file
    body = BodyModel.from_file(path)
    rng = np.random.default_rng(5)
    go, bp, tr, betas = rng.normal(size=(6, 3)), rng.normal(scale=0.5, size=(6, 69)), rng.normal(size=(6, 3)), rng.normal(size=NB)
    p = body.forward(go, bp, tr, betas)
    np.testing.assert_allclose(kinematics.rest_from_posed(p.joints, p.rotations, tr), body.rest_joints(betas), atol=1e-10)
    W = R.axis_angle_to_mat(np.array([0.2, 1.0, -0.4]))
    t = np.array([1.0, -2.0, 0.5])
    go2, tr2 = kinematics.change_world(go, tr, body.rest_joints(betas)[0], W, t)
    q = body.forward(go2, bp, tr2, betas)
    np.testing.assert_allclose(q.joints, p.joints @ W.T + t, atol=1e-10)
    np.testing.assert_allclose(q.vertices, p.vertices @ W.T + t, atol=1e-10)
