"""FRAPPE++ on raw person crops (``image_input="crops"``): crops cut from a pmx-synthetic sequence's
``color/`` frames around ``bbox.npy``, a train step on them, and the train / infer CLI."""

from __future__ import annotations

import os
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PMX_PROGRESS", "0")

from pmx.data.human import MatGeometry  # noqa: E402
from pmx.data.motionpro import read_sequence  # noqa: E402
from pmx.estimator import data as D  # noqa: E402
from pmx.estimator.config import get_config  # noqa: E402

CFG = get_config("tiny", "full", image_input="crops")       # what `train --config tiny --image-input crops` builds
M = CFG.model
MAT = MatGeometry.centred(M.mat_rows, M.mat_cols, 0.05)      # the tiny preset's 32 x 24 mat, 1.6 x 1.2 m
FRAMES = 16


pytestmark = pytest.mark.usefixtures("fast_compile")   # tiny models: compile time dominates


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """Two subjects, one short squat each, rendered by pmx.data.synth at 80 x 60 pixels."""
    from pmx.data.simple_motions import simple_motion
    from pmx.data.synth import SynthConfig, synthesize

    r = tmp_path_factory.mktemp("crops")
    for i, (subject, h) in enumerate((("S01", 1.62), ("S02", 1.78))):
        motion = simple_motion("squat", fps=30.0, num_frames=FRAMES, height=h, seed=i)
        cfg = SynthConfig(width=80, height=60, mat=MAT, feature_dim=128, seed=i, show_progress=False)
        synthesize(motion, cfg, r / "20260101" / subject / "squat")
    return r


@pytest.fixture(scope="module")
def seqs(root):
    return D.load_dataset(root, CFG, progress=False)


def test_crop_windows_square_margin_and_clamped():
    H, W = 60, 80
    boxes = np.array([[0, 30, 10, 40, 40, 1.0],      # inside: square around the centre, 1.2 x the height
                      [1, 0, 0, 10, 20, 1.0],        # top-left corner: shifted inside
                      [2, 0, 0, 80, 60, 1.0],        # the whole image: shrunk to fit
                      [3, 50, 20, 50, 20, 0.0]])     # degenerate box: at least 2 px
    r = D.crop_windows(boxes, (H, W), (16, 16), scale=1.2)
    side = r[:, 2] - r[:, 0]
    np.testing.assert_allclose(side, r[:, 3] - r[:, 1])                       # square
    np.testing.assert_allclose(side, [36.0, 24.0, 60.0, 2.0])
    np.testing.assert_allclose(0.5 * (r[0, :2] + r[0, 2:]), [35.0, 25.0])      # centred on the box
    np.testing.assert_allclose(r[1, :2], [0.0, 0.0])
    assert np.all(r[:, :2] >= 0) and np.all(r[:, 2] <= W) and np.all(r[:, 3] <= H)
    wide = D.crop_windows(boxes[:1], (H, W), (16, 32), scale=1.2)             # the crop's aspect is kept
    assert (wide[0, 2] - wide[0, 0]) == pytest.approx(2 * (wide[0, 3] - wide[0, 1]))


def test_crops_hold_the_person(root, seqs):
    assert [s.image.shape for s in seqs] == [(FRAMES,) + tuple(M.crop_size) + (3,)] * 2
    assert all(s.image.dtype == np.uint8 for s in seqs)
    folder = root / "20260101" / "S01" / "squat"
    seq = read_sequence(folder)
    kp = np.load(folder / "keypoints2d.npy")                                  # (T, 24, [u, v, visible]) px
    rect = D.crop_windows(seq.bbox, (60, 80), M.crop_size, CFG.data.crop_scale)
    uv = (kp[..., :2] - rect[:, None, :2]) / (rect[:, None, 2:] - rect[:, None, :2])   # in crop units
    assert np.all(np.abs(uv[:, 0] - 0.5) < 0.15), uv[:, 0]                   # the pelvis near the crop centre
    vis = kp[..., 2] > 0.5
    assert vis.sum() > 0.8 * vis.size and np.all((uv[vis] > 0) & (uv[vis] < 1))   # every visible joint inside
    # crop geometry, exactly: frames whose pixels encode their own coordinates (R = x, G = y)
    from PIL import Image

    probe = root.parent / "probe" / "20260101" / "S01" / "squat"
    shutil.copytree(folder, probe)
    yy, xx = np.mgrid[0:60, 0:80]
    grad = np.stack([xx, yy, np.zeros_like(xx)], -1).astype(np.uint8)
    for p in sorted((probe / "color").iterdir()):
        Image.fromarray(grad).save(p)
    crops = D.load_crops(probe, read_sequence(probe).rgb_paths, seq.bbox, M.crop_size, CFG.data.crop_scale)
    ch, cw = M.crop_size
    for t in (0, FRAMES - 1):
        x0, y0, x1, y1 = rect[t]
        ex = x0 + (np.arange(cw) + 0.5) * (x1 - x0) / cw - 0.5                # pixel centres at integer + 0.5
        ey = y0 + (np.arange(ch) + 0.5) * (y1 - y0) / ch - 0.5
        np.testing.assert_allclose(crops[t, 1:-1, 1:-1, 0], np.broadcast_to(ex[1:-1], (ch - 2, cw - 2)), atol=1.0)
        np.testing.assert_allclose(crops[t, 1:-1, 1:-1, 1], np.broadcast_to(ey[1:-1, None], (ch - 2, cw - 2)),
                                   atol=1.0)


def test_missing_color_or_boxes_name_the_folder(root, tmp_path):
    src = root / "20260101" / "S01" / "squat"
    a = tmp_path / "a"
    shutil.copytree(src, a)
    shutil.rmtree(a / "color")
    with pytest.raises(D.DatasetError, match=r"a/color: no RGB frames"):
        D.load_folder(a, CFG)
    b = tmp_path / "b"
    shutil.copytree(src, b)
    (b / "bbox.npy").unlink()
    with pytest.raises(D.DatasetError, match=r"b/bbox.npy: missing"):
        D.load_folder(b, CFG)
    # the features path does not need either
    assert D.load_folder(a, get_config("tiny", "full", feature_dim=128)).image.shape == (FRAMES, 128)


@pytest.mark.slow   # end to end: a crop-model train step, then `train` and `infer` through the CLI (~27 s)
def test_train_step_on_crops_then_train_and_infer_cli(root, seqs, tmp_path):
    from pmx.data.load import load_human
    from pmx.estimator.__main__ import main
    from pmx.estimator.train import create_train_state, make_train_step

    stats = D.compute_stats(seqs)
    win = D.make_windows([s.num_frames for s in seqs], M.window, M.window).take(np.arange(CFG.optim.batch_size))
    batch = D.make_batch(seqs, win, stats, M)
    assert batch["image"].shape == (CFG.optim.batch_size, M.context_frames) + tuple(M.crop_size) + (3,)
    assert batch["image"].dtype == np.float32 and 0.0 <= batch["image"].min() and batch["image"].max() <= 1.0
    _, state = create_train_state(CFG)
    step = make_train_step(CFG, None)                    # the same cached step the CLI's training uses
    jstats = {k: jnp.asarray(v) for k, v in stats.items()}
    losses = []
    for _ in range(6):
        state, metrics = step(state, batch, jstats)
        losses.append(float(metrics["loss"]))
    assert np.all(np.isfinite(losses)) and losses[-1] < 0.8 * losses[0], losses
    _, init = create_train_state(CFG)                    # the CNN is trained: its weights moved
    moved = jax.tree_util.tree_map(lambda a, b: float(jnp.abs(a - b).max()),
                                   state.params["params"]["image_encoder"], init.params["params"]["image_encoder"])
    assert max(jax.tree_util.tree_leaves(moved)) > 0

    run = tmp_path / "run"
    assert main(["train", "--data", str(root), "--out", str(run), "--config", "tiny", "--image-input", "crops"]) == 0
    out = tmp_path / "pred.npz"
    assert main(["infer", "--ckpt", str(run), "--seq", str(root / "20260101" / "S02" / "squat"),
                 "--out", str(out)]) == 0
    h = load_human(out)
    assert h.num_frames == FRAMES and h.joints.shape == (FRAMES, 24, 3) and h.contact_source == "mat"
    assert h.metadata.get("estimator") == "FRAPPE++"
