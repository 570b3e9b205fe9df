"""FRAPPE++ estimator: modules, masking, losses, a train step, checkpoints and inference (tiny sizes)."""

from __future__ import annotations

import contextlib
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pmx import rotations as rot
from pmx.body.kinematics import forward_kinematics_mats
from pmx.body.skeleton import rest_joints
from pmx.estimator import data as D
from pmx.estimator import hilbert
from pmx.estimator.config import ABLATIONS, Config, tiny_config, with_ablation
from pmx.estimator.losses import loss_terms, total_loss
from pmx.estimator.model import FrappePP
from pmx.estimator.regressor import NUM_BETAS, decode
from pmx.estimator.spe import CurveConv, SparsePressureEncoder, points_of_maps, select_points, select_points_numpy
from pmx.estimator.tcam import pool_neighbours

CFG = tiny_config()
M = CFG.model
# the reduce-on-plateau rule (an option since issue 29; the default schedule is the fixed cosine): the
# tests of its state in checkpoints and of its signal
PLATEAU_CFG = dataclasses.replace(CFG, optim=dataclasses.replace(CFG.optim, schedule="plateau"))


pytestmark = pytest.mark.usefixtures("fast_compile")   # tiny models: compile time dominates


def fake_sequence(T: int, seed: int, subject: str, m=M) -> D.SequenceArrays:
    """A random but consistent sequence: smooth poses, FK joints, a sparse mat under the feet."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, T)[:, None, None]
    aa = 0.3 * np.sin(2 * np.pi * (t + rng.uniform(0, 1, (1, 24, 3)))) * rng.uniform(0.2, 1, (1, 24, 3))
    aa[:, 0] = rot.mat_to_axis_angle(np.array([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]]))[None]
    R = rot.axis_angle_to_mat(aa).astype(np.float32)
    height = 1.6 + 0.1 * seed % 3
    transl = np.stack([0.2 * np.sin(3 * t[:, 0, 0]), 0.1 * t[:, 0, 0], np.full(T, 0.95)], -1).astype(np.float32)
    rest = rest_joints(1.0) * height
    joints = np.asarray(forward_kinematics_mats(R.astype(np.float64), rest, transl.astype(np.float64)).joints,
                        np.float32)
    pressure = np.zeros((T, m.mat_rows, m.mat_cols), np.uint8)
    for i in range(T):
        r, c = rng.integers(0, m.mat_rows - 3), rng.integers(0, m.mat_cols - 3)
        pressure[i, r:r + 3, c:c + 3] = rng.integers(20, 255, (3, 3))
    contact = np.zeros((T, 24), bool)
    contact[:, [7, 8, 10, 11]] = joints[:, [7, 8, 10, 11], 2] < np.median(joints[:, [7, 8, 10, 11], 2])
    feats = np.concatenate([joints[:, :4].reshape(T, 12)[:, :m.feature_dim]], -1) + 0.01 * rng.normal(size=(T, 12))
    return D.SequenceArrays(name=f"{subject}/m{seed}", subject=subject, fps=30.0, image=feats.astype(np.float32),
                            pressure=pressure, cam_axis=np.array([1.0, 0, 0], np.float32), rotmats=R,
                            betas=np.zeros((T, NUM_BETAS), np.float32), height=np.full(T, height, np.float32),
                            transl=transl, joints=joints, contact=contact).check()


@pytest.fixture(scope="module")
def seqs():
    return [fake_sequence(22, 0, "s1"), fake_sequence(17, 1, "s1"), fake_sequence(13, 2, "s2")]


# --------------------------------------------------------------------------------------------- Hilbert


def test_hilbert_bijection_and_adjacency():
    order = 4
    d = np.arange(4 ** order)
    x, y = hilbert.index_to_xy(d, order)
    assert np.array_equal(hilbert.xy_to_index(x, y, order), d)
    assert len(set(zip(x.tolist(), y.tolist()))) == 4 ** order            # every cell once
    assert np.all(np.abs(np.diff(x)) + np.abs(np.diff(y)) == 1)          # curve neighbours are grid neighbours
    rank = hilbert.mat_rank(10, 7, order)
    assert sorted(rank.ravel().tolist()) == list(range(70))
    with pytest.raises(ValueError, match="covers"):
        hilbert.mat_rank(40, 7, 4)


def test_select_points_hilbert_order_and_mask():
    rank = hilbert.mat_rank(M.mat_rows, M.mat_cols, M.hilbert_order)
    p = np.zeros((1, M.mat_rows, M.mat_cols), np.float32)
    cells = [(3, 4), (20, 2), (0, 0), (31, 23), (10, 10)]
    for i, (r, c) in enumerate(cells):
        p[0, r, c] = 0.2 + 0.1 * i
    pts, mask, idx = select_points(jnp.asarray(p), rank, 8, 0.05)
    assert int(mask.sum()) == 5 and bool(mask[0, :5].all()) and not bool(mask[0, 5:].any())
    got = [divmod(int(i), M.mat_cols) for i in idx[0, :5]]
    assert got == sorted(cells, key=lambda rc: rank[rc])
    assert np.all(np.asarray(pts)[0, 5:] == 0)
    np.testing.assert_allclose(np.asarray(pts)[0, :5, 2], [p[0, r, c] for r, c in got], rtol=1e-6)


# --------------------------------------------------------------------------------------------- SPE


def test_spe_masking_padding_and_empty_map():
    spe = SparsePressureEncoder(M)
    rng = np.random.default_rng(0)
    p = np.zeros((3, M.mat_rows, M.mat_cols), np.float32)
    p[0, 5:8, 6:9] = rng.uniform(0.3, 1.0, (3, 3))
    p[1, 20:22, 3:5] = rng.uniform(0.3, 1.0, (2, 2))
    # frame 2 stays empty
    # init and apply jitted: eager flax dispatches the encoder op by op (5 s and 3 s against 1 s and 0.5 s)
    params = jax.jit(spe.init)(jax.random.PRNGKey(0), jnp.asarray(p))
    apply = jax.jit(spe.apply)                                        # one compilation for the (3, rows, cols) maps
    out = apply(params, jnp.asarray(p))
    assert out.shape == (3, M.width) and bool(jnp.all(jnp.isfinite(out)))
    # inactive cells (below the threshold) may hold anything: same result
    noisy = p + rng.uniform(0, 0.9 * M.pressure_threshold, p.shape).astype(np.float32) * (p == 0)
    np.testing.assert_allclose(apply(params, jnp.asarray(noisy)), out, atol=1e-5)
    # a larger point budget only adds masked padding: same result with the same parameters
    spe_big = SparsePressureEncoder(dataclasses.replace(M, max_points=4 * M.max_points))
    np.testing.assert_allclose(jax.jit(spe_big.apply)(params, jnp.asarray(p)), out, atol=1e-5)
    # empty maps take the learned empty token: identical for every empty frame, differs from a real map
    empty = np.broadcast_to(0.5 * M.pressure_threshold, p.shape).astype(np.float32)
    np.testing.assert_allclose(apply(params, jnp.asarray(empty)), np.broadcast_to(out[2], out.shape), atol=1e-6)
    assert float(jnp.abs(out[2] - out[0]).max()) > 1e-3
    g = jax.jit(jax.grad(lambda pr: jnp.sum(spe.apply(pr, jnp.asarray(p))[2])))(params)
    assert float(jnp.abs(g["params"]["empty_token"]).sum()) > 0
    assert all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree_util.tree_leaves(g))


def test_pipeline_points_equal_in_graph_selection():
    """The data pipeline's numpy selection gives bit-identical SPE inputs to the in-graph one, also
    with ties (8-bit counts) and more active cells than the budget; the SPE output is the same."""
    rank = hilbert.mat_rank(M.mat_rows, M.mat_cols, M.hilbert_order)
    rng = np.random.default_rng(5)
    counts = (rng.integers(0, 8, (6, M.mat_rows, M.mat_cols)) * (rng.random((6, M.mat_rows, M.mat_cols)) < 0.3))
    counts[2] = 0                                                     # an empty frame
    counts[3, :4, :6] = 200                                           # 24 tied cells > 16 points
    p = counts.astype(np.uint8).astype(np.float32) / 255.0
    assert int((p[0] > M.pressure_threshold).sum()) > M.max_points
    pj, mj, cj = select_points(jnp.asarray(p), rank, M.max_points, M.pressure_threshold)
    pn, mn, cn = select_points_numpy(p, rank, M.max_points, M.pressure_threshold, chunk=4)
    np.testing.assert_array_equal(np.asarray(mj), mn)
    np.testing.assert_array_equal(np.asarray(pj), pn)
    np.testing.assert_array_equal(np.asarray(cj)[mn], cn[mn])
    assert not mn[2].any() and mn[3].all()
    spe = SparsePressureEncoder(M)
    params = spe.init(jax.random.PRNGKey(0), jnp.asarray(p))
    pts = points_of_maps(p.reshape(2, 3, M.mat_rows, M.mat_cols), M)
    assert pts["points"].shape == (2, 3, M.max_points, 3)
    np.testing.assert_allclose(spe.apply(params, pts).reshape(6, -1), spe.apply(params, jnp.asarray(p)), atol=1e-6)
    with pytest.raises(ValueError, match="max_points"):
        spe.apply(params, {"points": pts["points"][..., :5, :], "mask": pts["mask"][..., :5]})


def test_curve_conv_is_the_depthwise_convolution():
    import flax.linen as nn

    x = jnp.asarray(np.random.default_rng(2).normal(size=(3, 7, 8)).astype(np.float32))
    ref = nn.Conv(8, (3,), padding="SAME", feature_group_count=8)
    params = jax.tree_util.tree_map(lambda a: a + 0.3, ref.init(jax.random.PRNGKey(1), x))
    np.testing.assert_allclose(CurveConv(8).apply(params, x), ref.apply(params, x), atol=1e-6)


def test_batches_carry_points_for_spe_and_maps_for_conv(seqs):
    stats = D.compute_stats(seqs)
    win = D.make_windows([s.num_frames for s in seqs], M.window, M.window).take(np.arange(3))
    b = D.make_batch(seqs, win, stats, M)
    assert set(b["pressure"]) == {"points", "mask"}
    assert b["pressure"]["points"].shape == (3, M.context_frames, M.max_points, 3)
    idx, _ = D.context_indices(win.start, np.array([seqs[i].num_frames for i in win.seq]), M.window, M.neighbours)
    ref = points_of_maps(seqs[0].pressure[idx[1]].astype(np.float32) / 255.0, M)
    np.testing.assert_array_equal(b["pressure"]["points"][1], ref["points"])
    conv = with_ablation(CFG, "no_spe").model
    assert D.make_batch(seqs, win, stats, conv)["pressure"].shape == (3, M.context_frames, M.mat_rows, M.mat_cols)
    assert "pressure" not in D.make_batch(seqs, win, stats, with_ablation(CFG, "no_pressure").model)


# --------------------------------------------------------------------------------------------- image features


def test_image_features_hide_occluded_joints_and_are_deterministic():
    from pmx.data import image_features as imf

    rng = np.random.default_rng(0)
    T, H, W = 4, 48, 64
    frames = rng.integers(0, 255, (T, H, W, 3), dtype=np.uint8)
    boxes = np.tile([0.0, 20, 4, 44, 44], (T, 1))
    kp = np.concatenate([rng.uniform(20, 44, (T, 24, 2)), np.ones((T, 24, 1))], -1)
    kp[1, 5:9, 2] = 0                                                 # occluded joints
    K = np.array([[100.0, 0, 32], [0, 100, 24], [0, 0, 1]])
    dim = 100
    f = imf.image_features(frames, boxes, kp, K, dim=dim, seed=0)
    blk = f[:, dim - 75:dim - 27].reshape(T, 24, 2)
    np.testing.assert_array_equal(blk[1, 5:9], 0.0)                  # nothing of a hidden joint
    np.testing.assert_array_equal(f[:, dim - 27:dim - 3], kp[..., 2])
    c = imf.crop_boxes(boxes)
    exact = (kp[..., :2] - c[:, None, :2]) / c[:, None, 2:3]
    clean = imf.image_features(frames, boxes, kp, K, dim=dim, seed=0, keypoint_noise=0.0)
    moved = kp.copy()
    moved[1, 5:9, :2] += 7.0                                          # hidden joints move: same features
    np.testing.assert_array_equal(imf.image_features(frames, boxes, moved, K, dim=dim, seed=0, keypoint_noise=0.0),
                                  clean)
    vis = kp[..., 2] > 0
    np.testing.assert_allclose(clean[:, dim - 75:dim - 27].reshape(T, 24, 2)[vis], exact[vis], atol=1e-6)
    err = (blk - exact)[vis]
    assert 0.5 * imf.KEYPOINT_NOISE < err.std() < 1.5 * imf.KEYPOINT_NOISE
    np.testing.assert_array_equal(imf.image_features(frames, boxes, kp, K, dim=dim, seed=0), f)
    with pytest.raises(ValueError, match="noise"):
        imf.image_features(frames, boxes, kp, K, dim=dim, keypoint_noise=-1.0)


# --------------------------------------------------------------------------------------------- TCAM


def test_tcam_neighbour_pooling_matches_numpy():
    L, N, W = 3, 2, 4
    rng = np.random.default_rng(1)
    x = rng.normal(size=(2, (2 * N + 1) * L, W)).astype(np.float32)
    valid = np.ones((2, (2 * N + 1) * L), bool)
    valid[0, :L + 1] = False            # window t-2 gone entirely, t-1 partly
    valid[1, -2:] = False               # window t+2 partly
    cur, cur_valid, e, e_valid = pool_neighbours(jnp.asarray(x), jnp.asarray(valid), L, N)
    np.testing.assert_array_equal(cur, x[:, N * L:(N + 1) * L])
    for b in range(2):
        for k, i in enumerate([0, 1, 3, 4]):
            v = valid[b, i * L:(i + 1) * L]
            frames = x[b, i * L:(i + 1) * L][v]
            expect = frames.mean(axis=0) if len(frames) else np.zeros(W)
            np.testing.assert_allclose(e[b, k], expect, atol=1e-6)
            assert bool(e_valid[b, k]) == bool(v.any())


# --------------------------------------------------------------------------------------------- FCAM


def test_fcam_keeps_the_image_frame_of_each_query():
    """Pressure frames that look alike (a still stance while the arms move) must still fuse each frame's
    own image feature. Time-blind attention (slope 0 at init) gives every frame the same fused
    feature; the relative-position prior makes it follow the image frame."""
    from pmx.estimator.fcam import FCAM

    L, W = 6, 16
    rng = np.random.default_rng(0)
    f_p = jnp.asarray(np.broadcast_to(rng.normal(size=(1, 1, W)), (2, L, W)).astype(np.float32))
    f_rgb = jnp.asarray(rng.normal(size=(2, L, W)).astype(np.float32))
    valid = jnp.ones((2, L), bool).at[1, -2:].set(False)
    for slope in (0.0, 2.0):
        fcam = FCAM(W, 2, slope)
        params = fcam.init(jax.random.PRNGKey(0), f_p, f_rgb, valid)
        fused = np.asarray(fcam.apply(params, f_p, f_rgb, valid))[..., :W]
        spread = fused.std(axis=1).mean() / fused.std()
        if slope == 0.0:
            assert spread < 1e-5                                         # one feature for the whole window
        else:
            assert spread > 0.3
            bias = np.asarray(params["params"]["cross_attn"]["rel_bias"])
            np.testing.assert_allclose(bias[:, L - 1], 0.0)                  # offset 0
            np.testing.assert_allclose(bias[:, L - 1 + 3], [-6.0, -1.5])     # offset 3: -2 |3|, -0.5 |3|
    # invalid image frames are masked: changing them does not change the fused feature
    other = f_rgb.at[1, -2:].set(100.0)
    np.testing.assert_allclose(fcam.apply(params, f_p, other, valid), fcam.apply(params, f_p, f_rgb, valid),
                               atol=1e-5)


# --------------------------------------------------------------------------------------------- model


@pytest.mark.parametrize("ablation", ABLATIONS)
def test_model_shapes_every_ablation(ablation):
    """Shapes of every ablation, traced abstractly (no compilation); values are checked by the
    training and inference tests below."""
    m = with_ablation(CFG, ablation).model
    net = FrappePP(m)
    C = m.context_frames
    img = jnp.ones((2, C, m.feature_dim))
    p = jnp.zeros((2, C, m.mat_rows, m.mat_cols)) if m.uses_pressure else None
    v = jnp.ones((2, C), bool)
    params = jax.eval_shape(lambda: net.init(jax.random.PRNGKey(0), img, p, v))
    out = jax.eval_shape(lambda pr: net.apply(pr, img, p, v), params)
    assert out.shape == (2, m.window, 158)
    names = set(params["params"])
    assert ("pressure_encoder" in names) == m.uses_pressure
    assert ("fcam" in names) == (ablation in ("full", "no_spe", "no_tcam"))
    if m.uses_pressure:
        spe = "curve_conv" in params["params"]["pressure_encoder"]
        assert spe == (ablation in ("full", "no_tcam"))
    if m.uses_pressure:
        with pytest.raises(ValueError, match="needs pressure"):
            jax.eval_shape(lambda pr: net.apply(pr, img, None, v), params)


def test_spe_chunks_compute_the_same_function_with_the_same_parameters(seqs):
    """spe_chunk (the SPE over chunks of frames, nn.scan + nn.remat): the same parameter tree as one
    pass, the same output and the same gradients, for point sets (training) and dense maps (inference);
    a chunk that does not divide the frames (4 windows x 12 frames = 48, chunks of 5) pads and cuts."""
    stats = D.compute_stats(seqs)
    win = D.make_windows([s.num_frames for s in seqs], M.window, M.window)
    batch = D.make_batch(seqs, win.take(np.arange(4) % len(win)), stats, M)
    one, chunked = FrappePP(M), FrappePP(dataclasses.replace(M, spe_chunk=5))
    img, pts, v = batch["image"], batch["pressure"], batch["valid"]
    # jitted: eager flax dispatches op by op (58 s of this test on the 2-core box before)
    params = jax.jit(lambda k: one.init(k, img, pts, v))(jax.random.PRNGKey(0))
    params_c = jax.eval_shape(lambda k: chunked.init(k, img, pts, v), jax.random.PRNGKey(0))
    assert jax.tree_util.tree_structure(params) == jax.tree_util.tree_structure(params_c)
    assert [x.shape for x in jax.tree_util.tree_leaves(params)] == [x.shape for x in jax.tree_util.tree_leaves(params_c)]

    def loss(net, pr):
        return jnp.sum(net.apply(pr, img, pts, v) ** 2)

    (l1, g1), (l2, g2) = (jax.jit(jax.value_and_grad(lambda pr, net=net: loss(net, pr)))(params)
                          for net in (one, chunked))
    assert float(l2) == pytest.approx(float(l1), rel=1e-5)
    scale = max(float(jnp.abs(a).max()) for a in jax.tree_util.tree_leaves(g1))   # some leaves are ~0 (noise)
    for a, b in zip(jax.tree_util.tree_leaves(g1), jax.tree_util.tree_leaves(g2)):
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-4, atol=1e-5 * scale)
    maps = jnp.asarray(seqs[0].pressure[:7].astype(np.float32) / 255.0)      # 7 frames, chunks of 5
    f1, f2 = (jax.jit(lambda pr, net=net: net.apply(pr, img[0, :7], maps, method=FrappePP.encode)[1])(params)
              for net in (one, chunked))
    assert f2.shape == (7, M.width)
    np.testing.assert_allclose(np.asarray(f2), np.asarray(f1), rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="spe_chunk must be >= 0"):
        dataclasses.replace(M, spe_chunk=-1)


def test_a_resume_keeps_the_runs_config_but_this_invocations_spe_chunk():
    from pmx.estimator.train import resume_config
    saved = CFG
    given = dataclasses.replace(CFG, model=dataclasses.replace(M, spe_chunk=7, width=32),
                                optim=dataclasses.replace(CFG.optim, epochs=9))
    r = resume_config(saved, given, keep_optim=False)
    assert r.model == dataclasses.replace(M, spe_chunk=7) and r.optim == saved.optim and r.data == saved.data
    assert resume_config(saved, given, keep_optim=True).optim == given.optim
    assert r.preset == saved.preset


def _perfect_theta(batch, stats):
    sixd = rot.mat_to_6d(batch["rotmats"]).reshape(batch["rotmats"].shape[:2] + (-1,))
    h = (batch["height"] - stats["height_mean"]) / stats["height_std"]
    t = (batch["transl"] - stats["transl_mean"]) / stats["transl_std"]
    return jnp.asarray(np.concatenate([sixd, batch["betas"], h[..., None], t], -1))


def test_loss_is_zero_at_the_ground_truth(seqs):
    stats = D.compute_stats(seqs)
    win = D.make_windows([s.num_frames for s in seqs], M.window, M.window)
    batch = D.make_batch(seqs, win, stats, M)
    terms, pred = loss_terms(_perfect_theta(batch, stats), batch, stats)
    for k, v in terms.items():
        assert abs(float(v)) < 1e-8, (k, float(v))
    np.testing.assert_allclose(np.asarray(pred["joints"]) * batch["frame_valid"][..., None, None],
                               batch["joints"] * batch["frame_valid"][..., None, None], atol=1e-5)
    theta = _perfect_theta(batch, stats).at[..., -3].add(0.1)      # shift the normalised x translation
    terms, _ = loss_terms(theta, batch, stats)
    sx = float(stats["transl_std"][0])
    assert float(terms["transl"]) == pytest.approx((0.1 * sx) ** 2, rel=1e-4)
    assert float(terms["joints"]) < 1e-8                            # root-relative: unchanged


def test_train_step_lowers_loss(seqs):
    from pmx.estimator.train import create_train_state, make_train_step

    cfg = CFG
    stats = D.compute_stats(seqs)
    win = D.make_windows([s.num_frames for s in seqs], M.window, M.window)
    batch = D.make_batch(seqs, win.take(np.arange(4)), stats, M)
    model, state = create_train_state(cfg)
    step = make_train_step(cfg)
    jstats = {k: jnp.asarray(v) for k, v in stats.items()}
    losses = []
    for _ in range(6):
        state, metrics = step(state, batch, jstats)
        losses.append(float(metrics["loss"]))
    assert losses[-1] < 0.8 * losses[0], losses


def test_windows_and_split(seqs):
    win = D.make_windows([22, 13], 4, 4)
    assert win.start.tolist() == [0, 4, 8, 12, 16, 20, 0, 4, 8, 12]
    idx, valid = D.context_indices(np.array([0, 20]), np.array([22, 22]), 4, 1)
    assert idx[0].tolist() == [0] * 5 + list(range(1, 8)) and valid[0].tolist() == [False] * 4 + [True] * 8
    assert valid[1].tolist() == [True] * 6 + [False] * 6
    train, val = D.split_by_subject(seqs, 0.2)
    assert {s.subject for s in train} == {"s1"} and {s.subject for s in val} == {"s2"}
    bad = dataclasses.replace(seqs[0], transl=seqs[0].transl[:-1])
    with pytest.raises(D.DatasetError, match="transl has 21 frames"):
        bad.check()


@pytest.mark.slow   # end to end: five short training runs with stops and resumes (~20 s)
def test_checkpoint_resume_is_exact_and_corruption_is_reported(tmp_path, seqs):
    """A resumed run equals an uninterrupted one, also after SIGTERM during a checkpoint save, a
    second SIGTERM that cuts that save short, or SIGTERM between two training steps."""
    from pmx.estimator.infer import load_predictor
    from pmx.estimator.train import train_and_evaluate
    from pmx.run.checkpoint import CheckpointError, Checkpointer
    from pmx.run.stop import TrainingStopped

    kw = dict(seqs=seqs, quiet=True, log_every=1)
    train_and_evaluate(PLATEAU_CFG, None, tmp_path / "a", epochs=2, **kw)
    recs = _records(tmp_path / "a")
    assert any(r["kind"] == "val" and r.get("test/MPJPE") is not None for r in recs)
    # the plateau state (here driven by the training loss: no subject has enough sequences for a val
    # split) is part of the checkpoint, so every resumed run below repeats the uninterrupted schedule
    assert len([r["schedule/lr_scale"] for r in recs if r["kind"] == "val"]) == 2
    assert sum(r["kind"] == "train" and r["epoch"] == 1 for r in recs) >= 2   # the mid-epoch stop below
    # b: SIGTERM while epoch 1's checkpoint is written: the save finishes, the run stops after it
    with _signals_during_saves({1: 1}), pytest.raises(TrainingStopped) as stopped:
        train_and_evaluate(PLATEAU_CFG, None, tmp_path / "b", epochs=2, **kw)
    assert str(stopped.value).startswith(f"SIGTERM: stopped after epoch 1; checkpoint 1 ({tmp_path / 'b'}")
    assert "is the final one" in str(stopped.value) and "unfinished" not in str(stopped.value)
    assert stopped.value.last["train/loss"] == [r for r in recs if r["kind"] == "val"][0]["train/loss"]
    # c: a second SIGTERM during epoch 2's save cuts it short; checkpoint 1 stays the final one
    with _signals_during_saves({2: 2}), pytest.raises(TrainingStopped) as stopped:
        train_and_evaluate(PLATEAU_CFG, None, tmp_path / "c", epochs=2, **kw)
    assert str(stopped.value).startswith("stopped at once during the checkpoint of epoch 2; checkpoint 1 (")
    assert "the unfinished 2.orbax-checkpoint-tmp is ignored" in str(stopped.value)
    assert Checkpointer(tmp_path / "c" / "checkpoints").latest_step() == 1
    # d: SIGTERM after epoch 2's first training step: the rest of the epoch is not run
    with _signal_at_train_record(step=_first_step_of(recs, epoch=1)), pytest.raises(TrainingStopped) as stopped:
        train_and_evaluate(PLATEAU_CFG, None, tmp_path / "d", epochs=2, **kw)
    assert str(stopped.value).startswith("SIGTERM: stopped in epoch 2 after 1 training steps, which are dropped")
    assert "checkpoint 1 (" in str(stopped.value)
    for run in "bcd":   # each resumes from checkpoint 1 and ends as the uninterrupted run did
        train_and_evaluate(PLATEAU_CFG, None, tmp_path / run, epochs=2, resume=True, **kw)
        pa, pb = load_predictor(tmp_path / "a"), load_predictor(tmp_path / run)
        for x, y in zip(jax.tree_util.tree_leaves(pa.params), jax.tree_util.tree_leaves(pb.params)):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
        assert _records(tmp_path / run) == recs, run   # the records of cut-short work were removed
        assert not Checkpointer(tmp_path / run / "checkpoints").unfinished()
    # corrupt every file of the last checkpoint: a clear error naming it
    step_dir = tmp_path / "a" / "checkpoints" / "2"
    for f in step_dir.rglob("*"):
        if f.is_file():
            f.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="checkpoints/2"):
        load_predictor(tmp_path / "a")


def _records(run):
    import json
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]


def _first_step_of(recs, epoch):
    return min(r["step"] for r in recs if r["kind"] == "train" and r["epoch"] == epoch)


@contextlib.contextmanager
def _signals_during_saves(plan):
    from stop_signals import signals_during_saves
    undo = signals_during_saves(plan)
    try:
        yield
    finally:
        undo()


@contextlib.contextmanager
def _signal_at_train_record(step):
    """SIGTERM while the training record of ``step`` is written (between two training steps)."""
    import os
    import signal
    from pmx.estimator import train
    log = train.log_record

    def log_and_signal(logger, kind, s, epoch, values):
        log(logger, kind, s, epoch, values)
        if kind == "train" and s == step:
            os.kill(os.getpid(), signal.SIGTERM)
    train.log_record = log_and_signal
    try:
        yield
    finally:
        train.log_record = log


@pytest.fixture(scope="module")
def predictor(seqs):
    from pmx.estimator.infer import Predictor
    from pmx.estimator.train import create_train_state

    model, state = create_train_state(CFG, seed=3)
    return model, Predictor(cfg=CFG, params=state.params, stats=D.compute_stats(seqs), run="test",
                            encode_chunk=8, decode_batch=2)


def test_predictor_matches_windowed_model(seqs, predictor):
    """Inference's encode-once path gives the same per-frame output as the model on windows."""
    model, pr = predictor
    stats = pr.stats
    s = seqs[0]
    pred = pr.predict(s)
    assert pred["joints"].shape == (s.num_frames, 24, 3)
    win = D.make_windows([s.num_frames], M.window, M.window)
    batch = D.make_batch([s], win, stats, M)
    theta = model.apply(pr.params, batch["image"], batch["pressure"], batch["valid"])
    ref = decode(theta.reshape(-1, theta.shape[-1])[: s.num_frames], {k: jnp.asarray(v) for k, v in stats.items()})
    np.testing.assert_allclose(pred["transl"], np.asarray(ref["transl"]), atol=1e-4)
    np.testing.assert_allclose(pred["rotmats"], np.asarray(ref["rotmats"]), atol=1e-4)


def _sequence_folder(tmp_path, s):
    """A MotionPRO-layout folder (with its pressure mat) of the training sequence ``s``."""
    from pmx.data.human import MatGeometry
    from pmx.data.motionpro import MotionProSequence, write_sequence

    T = s.num_frames
    mat = MatGeometry(rows=M.mat_rows, cols=M.mat_cols, cell_m=0.05, origin_x=-0.8, origin_y=-0.6)
    aa = rot.mat_to_axis_angle(s.rotmats.astype(np.float64))
    smpl = {"betas": np.zeros(10), "body_pose": aa[:, 1:].reshape(T, 69), "global_orient": aa[:, 0],
            "transl": s.transl.astype(np.float64)}
    folder = tmp_path / "20260101" / "S9" / "walk"
    write_sequence(folder, MotionProSequence(folder=folder, pressure=s.pressure / 255.0, smpl=smpl, fps=30.0,
                                             features=s.image, mat=mat,
                                             metadata={"world_from_smpl": np.eye(3).tolist()}))
    return folder


def test_infer_writes_a_human_file(tmp_path, seqs, predictor):
    """A MotionPRO-layout folder -> infer -> a pmx human npz that load_human reads back."""
    from pmx.data.load import load_human
    from pmx.estimator.infer import infer_sequence

    s = seqs[1]
    T = s.num_frames
    folder = _sequence_folder(tmp_path, s)
    pr = predictor[1]
    info = infer_sequence(None, folder, tmp_path / "est.npz", predictor=pr)
    assert info["frames"] == T
    m = load_human(tmp_path / "est.npz")
    assert m.num_frames == T and m.joints.shape == (T, 24, 3) and m.contact_source == "mat"
    # the file holds the model's estimate (not the ground truth the folder also carries) ...
    np.testing.assert_allclose(m.joints, pr.predict(s)["joints"], atol=1e-5)
    assert np.abs(m.joints - s.joints).max() > 1e-2
    # ... and the pressure offset of the mat loads under its feet, by the definition: the right
    # foot's share of the load, exactly k = 2 where neither foot carries more than the noise floor
    from pmx.data.mat import DEFAULT_MIN_LOAD
    left, right = (np.where(m.foot_load[:, i] > DEFAULT_MIN_LOAD, m.foot_load[:, i], 0.0) for i in (0, 1))
    airborne = left + right == 0
    np.testing.assert_allclose(m.pressure_offset[airborne], 2.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(m.pressure_offset[~airborne], right[~airborne] / (left + right)[~airborne], atol=1e-5)
    assert airborne.any() and not airborne.all()   # both cases occur in this sequence
    assert m.metadata.get("estimator") == "FRAPPE++"


def test_a_model_without_the_pressure_branch_takes_no_contacts_from_the_mat(tmp_path, seqs):
    """The w/o-pressure ablation (the RGB-only stand-in) infers on a folder that has a mat: its
    contact labels and o(t) come from its own predicted joints (the geometric rule), never from the
    mat it did not read."""
    from pmx.data.contacts import foot_contact_from_joints, geometric_contacts, geometric_foot_loads
    from pmx.data.load import load_human
    from pmx.estimator.config import with_ablation
    from pmx.estimator.infer import Predictor, infer_sequence
    from pmx.estimator.train import create_train_state
    from pmx.pressure import pressure_offset

    cfg = with_ablation(CFG, "no_pressure")
    _, state = create_train_state(cfg, seed=3)
    pr = Predictor(cfg=cfg, params=state.params, stats=D.compute_stats(seqs), run="test", encode_chunk=8,
                   decode_batch=2)
    folder = _sequence_folder(tmp_path, seqs[1])
    infer_sequence(None, folder, tmp_path / "est.npz", predictor=pr)
    m = load_human(tmp_path / "est.npz")
    assert m.contact_source == "geometry"
    contact = geometric_contacts(m.joints, m.joint_rot, m.fps, m.height)
    np.testing.assert_array_equal(m.contact, contact)
    loads = geometric_foot_loads(m.joints, m.joint_rot, contact, m.height)   # in body weights
    np.testing.assert_allclose(m.pressure_offset, pressure_offset(loads[:, 0], loads[:, 1]), atol=1e-9)
    # double support: the CoM split, strictly between the feet (the mat's noise floor, in mat units,
    # must not zero a body-weight load); single support 0 or 1; flight exactly 2
    fc = foot_contact_from_joints(contact)                                   # (T, 2) [left, right]
    both, left, right = fc.all(-1), fc[:, 0] & ~fc[:, 1], fc[:, 1] & ~fc[:, 0]
    assert both.any()
    assert np.all((m.pressure_offset[both] > 0) & (m.pressure_offset[both] < 1))
    np.testing.assert_allclose(m.pressure_offset[left], 0.0, atol=1e-5)
    np.testing.assert_allclose(m.pressure_offset[right], 1.0, atol=1e-5)
    np.testing.assert_allclose(m.pressure_offset[~fc.any(-1)], 2.0, rtol=0, atol=1e-12)


# --------------------------------------------------------------------------------------------- schedule / splits


def _bare_state():
    from pmx.estimator.train import TrainState
    return TrainState(step=jnp.zeros((), jnp.int32), epoch=jnp.zeros((), jnp.int32), params={}, opt_state=(),
                      lr_scale=jnp.ones((), jnp.float32), best_val=jnp.asarray(jnp.inf, jnp.float32),
                      bad_epochs=jnp.zeros((), jnp.int32))


@pytest.mark.parametrize("factor,patience,floor", [(0.5, 2, 1 / 16), (0.3, 3, 0.05)])
def test_plateau_scale_follows_its_closed_form_down_to_the_floor(factor, patience, floor):
    from pmx.estimator.train import plateau_update

    cfg = dataclasses.replace(CFG, optim=dataclasses.replace(CFG.optim, plateau_factor=factor,
                                                             plateau_patience=patience, min_lr_scale=floor))
    state = _bare_state()
    for e in range(1, 31):                       # a flat loss: epoch 1 sets the best, every later one is bad
        state = plateau_update(state, 0.5, cfg)
        k = (e - 1) // patience                  # reductions after e epochs
        assert float(state.lr_scale) == pytest.approx(max(floor, factor ** k), rel=1e-6), e
    assert float(state.lr_scale) == pytest.approx(floor)   # reached, and held there
    # an improvement beyond the threshold resets the count; a smaller one does not
    state = plateau_update(_bare_state(), 1.0, cfg)
    state = plateau_update(state, 1.0 - 0.5 * cfg.optim.plateau_threshold, cfg)
    assert int(state.bad_epochs) == 1 and float(state.best_val) == 1.0
    state = plateau_update(state, 0.9, cfg)
    assert int(state.bad_epochs) == 0 and float(state.best_val) == pytest.approx(0.9)


def test_cosine_schedule_follows_its_closed_form():
    from pmx.estimator.train import cosine_scale, schedule_update

    E, floor = 7, 1 / 16
    cfg = dataclasses.replace(CFG, optim=dataclasses.replace(CFG.optim, schedule="cosine", min_lr_scale=floor,
                                                             decay_start=0.0))
    state = _bare_state()
    for done in range(1, E + 3):                 # the scale of epoch `done` (0-based), the loss is ignored
        state = schedule_update(state, done, 123.0 * done, cfg, E)
        want = floor + (1 - floor) * 0.5 * (1 + np.cos(np.pi * min(done, E - 1) / (E - 1)))
        assert float(state.lr_scale) == pytest.approx(want, rel=1e-6)
    assert cosine_scale(0, E, floor) == 1.0 and cosine_scale(E - 1, E, floor) == pytest.approx(floor)
    assert cosine_scale((E - 1) / 2, E, floor) == pytest.approx((1 + floor) / 2)
    assert np.isinf(float(state.best_val))       # the plateau state is untouched
    # with a hold: 21 epochs, decay_start 0.75 -> the full rate through epoch 15, then a cosine over the
    # last 5 epochs to the floor (epoch 20), half-way at epoch 17.5
    hold = [cosine_scale(e, 21, floor, 0.75) for e in range(21)]
    assert hold[:16] == [1.0] * 16 and hold[20] == pytest.approx(floor)
    assert cosine_scale(17.5, 21, floor, 0.75) == pytest.approx((1 + floor) / 2)
    assert all(a > b for a, b in zip(hold[15:], hold[16:]))
    with pytest.raises(ValueError, match="schedule"):
        dataclasses.replace(CFG.optim, schedule="step")
    with pytest.raises(ValueError, match="decay_start"):
        dataclasses.replace(CFG.optim, decay_start=1.0)


def test_default_schedule_does_not_depend_on_validation_noise():
    """Every preset's default schedule gives the same learning rates for a validation-loss sequence
    and a copy perturbed by 0.2 % (the size of the differences between two processors' runs): the
    rates are a function of the epoch alone. The plateau rule, given two such sequences, does not
    (so the comparison can fail)."""
    from pmx.estimator.config import PRESETS
    from pmx.estimator.train import schedule_update

    E = 20
    rng = np.random.default_rng(0)
    losses = 1.0 / (1.0 + 0.3 * np.arange(E)) + 0.02 * rng.standard_normal(E)
    noisy = losses * (1.0 + 0.002 * rng.standard_normal(E))

    def rates(cfg, seq):
        state, out = _bare_state(), []
        for e, loss in enumerate(seq):
            state = schedule_update(state, e + 1, float(loss), cfg, E)
            out.append(float(state.lr_scale))
        return out

    for name, make in PRESETS.items():
        cfg = make()
        assert cfg.optim.schedule == "cosine", name
        assert rates(cfg, losses) == rates(cfg, noisy), name
        assert rates(cfg, losses)[-1] == pytest.approx(cfg.optim.min_lr_scale), name
    # the plateau rule on a loss that stalls within its 0.1 % threshold: a 0.2 % wobble moves a halving
    flat = np.full(E, 1.0)
    wobble = flat * (1.0 - 0.002 * (np.arange(E) % 2))
    plateau = dataclasses.replace(CFG, optim=dataclasses.replace(CFG.optim, schedule="plateau", plateau_patience=2))
    assert rates(plateau, flat) != rates(plateau, wobble)


def test_training_steps_with_one_seed_give_identical_parameters(seqs):
    """Two runs of the training step sequence from the same seed, in one process, end with the same
    parameters and optimiser state bit for bit (the property behind ``--resume``); another seed gives
    other parameters. Across processors the bits differ, which is why results are reported over seeds."""
    from pmx.estimator.train import _jnp_stats, create_train_state, make_train_step

    stats = D.compute_stats(seqs)
    jstats = _jnp_stats(stats)
    win = D.make_windows([s.num_frames for s in seqs], M.window, CFG.data.stride)
    step = make_train_step(CFG)

    def run(seed):
        _, state = create_train_state(CFG, seed)
        for epoch in range(2):
            for batch in D.iterate_batches(seqs, win, stats, M, CFG.optim.batch_size,
                                           epoch_seed=seed * 100003 + epoch):
                state, _ = step(state, batch, jstats)
        return jax.device_get(state)

    a, b, other = run(0), run(0), run(1)
    assert int(a.step) >= 2
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    assert len(la) == len(lb) and all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(la, lb))
    assert not all(np.array_equal(np.asarray(x), np.asarray(y))
                   for x, y in zip(jax.tree_util.tree_leaves(a.params), jax.tree_util.tree_leaves(other.params)))


def _named(subject: str, motion: str):
    import types
    return types.SimpleNamespace(subject=subject, name=f"20260101/{subject}/{motion}", num_frames=10)


def test_train_subject_validation_split_is_deterministic_and_keeps_every_motion():
    motions = [f"m{j}" for j in range(9)]
    seqs = [_named(f"S0{i}", m) for i in range(1, 5) for m in motions]
    rest, test = D.split_by_subject(seqs, 0.2)
    assert {s.subject for s in test} == {"S04"} and len(test) == 9
    fit, val = D.split_within_subjects(rest, 0.1)
    assert len(val) == 3 and sorted(s.subject for s in val) == ["S01", "S02", "S03"]
    assert len({s.name.rsplit("/", 1)[1] for s in val}) == 3          # a different motion per subject
    for m in motions:                                                  # every motion still trained on
        assert sum(s.name.endswith("/" + m) for s in fit) >= 2
    assert {s.name for s in fit} | {s.name for s in val} == {s.name for s in rest}
    assert not {s.name for s in fit} & {s.name for s in val}
    fit2, val2 = D.split_within_subjects(list(reversed(rest)), 0.1)   # order of the input does not matter
    assert sorted(s.name for s in val2) == sorted(s.name for s in val)
    assert D.split_within_subjects(rest, 0.0)[1] == []
    one = [_named("A", "x"), _named("B", "x"), _named("B", "y")]      # a subject never loses its last sequence
    fit, val = D.split_within_subjects(one, 0.5)
    assert [s.name for s in val] == ["20260101/B/x"] and {s.subject for s in fit} == {"A", "B"}
    with pytest.raises(ValueError, match="fraction"):
        D.split_within_subjects(rest, 1.0)


def test_schedule_signal_comes_from_the_training_subjects_only(tmp_path, monkeypatch):
    """The plateau rule gets the val split's loss (training subjects' sequences), never a test-subject
    sequence; split.json names the three splits; the done line reports the test split in mm."""
    import json

    from pmx.estimator import train as T
    from pmx.run.checkpoint import CheckpointError

    seqs = [fake_sequence(12, k, s) for s in ("a", "b") for k in range(5)] + [fake_sequence(12, 7, "c"),
                                                                              fake_sequence(12, 8, "c")]
    calls, signals = [], []
    real_validate, real_plateau = T.validate, T.plateau_update

    def spy_validate(eval_step, params, vseqs, stats, cfg, prefix="val"):
        out = real_validate(eval_step, params, vseqs, stats, cfg, prefix=prefix)
        calls.append((prefix, [s.name for s in vseqs], out[f"{prefix}/loss"]))
        return out

    def spy_plateau(state, loss, cfg):
        signals.append(loss)
        return real_plateau(state, loss, cfg)

    monkeypatch.setattr(T, "validate", spy_validate)
    monkeypatch.setattr(T, "plateau_update", spy_plateau)
    last = T.train_and_evaluate(PLATEAU_CFG, None, tmp_path / "r", epochs=2, seqs=seqs, quiet=True)
    split = json.loads((tmp_path / "r" / "split.json").read_text())
    test_names = {s.name for s in seqs if s.subject == "c"}
    assert set(split["test"]) == test_names and split["test_subjects"] == ["c"] and split["test_frames"] == 24
    assert len(split["val"]) == 2 and {n.split("/")[0] for n in split["val"]} == {"a", "b"}
    assert not set(split["val"]) & set(split["train"]) and not test_names & set(split["train"])
    val_losses = [loss for p, names, loss in calls if p == "val"]
    assert len(signals) == 2 and signals == val_losses                  # each epoch: the val split's loss
    assert all(set(names) == set(split["val"]) for p, names, _ in calls if p == "val")
    assert all(set(names) == test_names for p, names, _ in calls if p == "test")
    assert last["test/loss"] not in signals
    line = T.summary_line(last, split, schedule="plateau")
    assert f"MPJPE {1e3 * last['test/MPJPE']:.1f}" in line and "held-out subject c (2 sequences, 24 frames)" in line
    assert "Jitter 10 m/s^3" in line and "val split of the training subjects (2 sequences)" in line
    # a run written before the split existed (its 'val' was the held-out subject) is not resumed
    json.dump({"train": split["train"] + split["val"], "val": split["test"]}, open(tmp_path / "r" / "split.json", "w"))
    with pytest.raises(CheckpointError, match="validation split of the training subjects"):
        T.train_and_evaluate(PLATEAU_CFG, None, tmp_path / "r", epochs=3, seqs=seqs, quiet=True, resume=True)
