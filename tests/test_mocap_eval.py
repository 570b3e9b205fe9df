"""python -m pmx.eval mocap: per-sequence metrics on hand-computable cases, units, table, CLI."""

from __future__ import annotations


import numpy as np
import pytest

from pmx.body.kinematics import forward_kinematics
from pmx.body.skeleton import rest_joints
from pmx.body.smpl_tree import SMPL_TO_ZUP
from pmx import rotations as rot
from pmx.eval import mocap


def _walk(T=30, speed=0.01):
    """A body gliding along +x at ``speed`` m/frame, feet labelled in contact, on the floor."""
    g = np.zeros((T, 24, 3))
    g[:] = rest_joints(1.7)[None] @ SMPL_TO_ZUP.T
    g[..., 2] -= g[..., 2].min()
    g[..., 0] += speed * np.arange(T)[:, None]
    contact = np.zeros((T, 24), bool)
    contact[:, list(mocap.FOOT_JOINTS)] = True
    return g, contact


def test_constant_offset_is_global_error_only():
    g, c = _walk()
    d = np.array([0.03, -0.04, 0.0])                 # 5 cm
    verts = g[:, :1] + np.random.default_rng(0).normal(scale=0.2, size=(1, 40, 3))   # a mesh riding on the root
    r = mocap.sequence_metrics(g + d, g, c, fps=30.0, pred_verts=verts + d, gt_verts=verts)
    for k in ("MPJPE", "PMPJPE", "PVE", "Accel", "WMPJPE", "WAMPJPE", "RTE", "LPM"):
        assert r[k] == pytest.approx(0.0, abs=1e-9), k
    assert r["GTraj"] == pytest.approx(0.05) and r["GMPJPE"] == pytest.approx(0.05)
    assert r["Jitter"] == pytest.approx(0.0, abs=1e-6)         # linear motion: no third difference
    assert r["FS"] == pytest.approx(0.01)                       # feet move 1 cm per contact frame
    assert r["WBCE"] == pytest.approx(np.abs(g[:, list(mocap.FOOT_JOINTS), 2]).mean())
    # a vertex moved relative to the root is a pose error: 40 vertices, one 8 cm off -> 2 mm
    moved = verts + d
    moved[:, 7, 2] += 0.08
    assert mocap.sequence_metrics(g + d, g, c, 30.0, moved, verts)["PVE"] == pytest.approx(0.08 / 40)
    assert np.isnan(mocap.sequence_metrics(g, g, c, fps=30.0)["PVE"])       # no vertices: n/a


def test_root_relative_error_and_units():
    g, c = _walk(T=10, speed=0.0)
    p = g.copy()
    p[:, 20, 2] += 0.024                             # left wrist 24 mm too high
    r = mocap.sequence_metrics(p, g, c, fps=30.0)
    assert r["MPJPE"] == pytest.approx(0.024 / 24)
    assert r["GMPJPE"] == pytest.approx(0.024 / 24)
    assert r["FS"] == pytest.approx(0.0) and r["LPM"] == pytest.approx(0.0, abs=1e-9)
    paper = mocap.to_paper(r)
    assert paper["MPJPE"] == pytest.approx(1.0)     # mm
    table = mocap.format_table({"x": r}, "ablation")
    assert "| x | 1.0 |" in table and "Ablation study" in table


def test_jitter_of_a_cubic():
    g, c = _walk(T=12, speed=0.0)
    t = np.arange(12) / 30.0
    p = g + np.stack([t ** 3, 0 * t, 0 * t], -1)[:, None, :]     # x = t^3: third derivative 6 m/s^3
    r = mocap.sequence_metrics(p, g, c, fps=30.0)
    assert r["Jitter"] == pytest.approx(6.0, rel=1e-6)
    assert mocap.to_paper({"Jitter": r["Jitter"]}, "paper")["Jitter"] == pytest.approx(60.0, rel=1e-6)  # dm/s^3
    assert mocap.to_paper({"Jitter": r["Jitter"]})["Jitter"] == pytest.approx(0.6, rel=1e-6)   # 10 m/s^3


def test_table_cells_keep_small_values_and_name_their_units():
    assert [mocap.format_cell(v) for v in (33.24, 1.5, 0.25, 0.0056, 0.0, 5.8e-6, -0.25, float("nan"), None)] == \
        ["33.2", "1.5", "0.25", "0.0056", "0.0", "0.0", "-0.25", "n/a", "n/a"]
    row = {"MPJPE": 0.0332, "PMPJPE": 0.0247, "PVE": 0.0475, "Accel": 0.0015}
    assert "| FRAPPE++ | 33.2 | 24.7 | 47.5 | 1.5 |" in mocap.format_table({"FRAPPE++": row}, "pose")
    literal = mocap.format_table({"FRAPPE++": row}, "pose", "paper")
    assert "| 0.0015 |" in literal and "Accel m/frame^2" in literal


def test_aggregate_weights_by_frames_and_skips_nan():
    rows = [{"MPJPE": 0.01, "FS": float("nan")}, {"MPJPE": 0.04, "FS": 0.002}]
    agg = mocap.aggregate_rows(rows, [30, 10])
    assert agg["MPJPE"] == pytest.approx((0.3 + 0.4) / 40)
    assert agg["FS"] == pytest.approx(0.002)


def test_shape_mismatch_is_reported():
    g, c = _walk()
    with pytest.raises(mocap.MocapEvalError, match="must both be"):
        mocap.sequence_metrics(g[:-1], g, c, 30.0)
    with pytest.raises(mocap.MocapEvalError, match="contact labels"):
        mocap.sequence_metrics(g, g, c[:-1], 30.0)


def _human(T, shift=0.0, source=""):
    from pmx.data.human import HumanMotion
    go = np.tile(rot.mat_to_axis_angle(SMPL_TO_ZUP), (T, 1))
    bp = np.zeros((T, 23, 3))
    tr = np.zeros((T, 3))
    tr[:, 0] = np.linspace(0, 0.3, T) + shift
    tr[:, 2] = 0.9
    posed = forward_kinematics(go, bp, tr, rest_joints(1.7))
    contact = np.zeros((T, 24), bool)
    contact[:, [7, 10]] = True
    return HumanMotion(fps=30.0, global_orient=go, body_pose=bp, transl=tr, joints=np.asarray(posed.joints),
                       joint_rot=np.asarray(posed.rotations), contact=contact, contact_source="geometry",
                       source=source)


def test_cli_table_and_errors(tmp_path, capsys):
    from pmx.data.load import save_human
    save_human(_human(40), tmp_path / "gt.npz")
    save_human(_human(40, shift=0.02), tmp_path / "pred.npz")
    save_human(_human(30), tmp_path / "short.npz")
    args = mocap.parse(["--pred", str(tmp_path / "pred.npz"), "--label", "shifted",
                          "--gt", str(tmp_path / "gt.npz"), "--json", str(tmp_path / "m.json")])
    assert mocap.run(args) == 0
    out = capsys.readouterr().out
    assert "| shifted | 0.0 | 0.0 | n/a | 0.0 |" in out                       # pose table: root-relative
    import json
    m = json.loads((tmp_path / "m.json").read_text())
    assert m["shifted"]["paper_units"]["GTraj"] == pytest.approx(20.0, abs=1e-3)   # 2 cm
    assert m["shifted"]["convention"] == "peers" and "Accel mm/frame^2" in m["shifted"]["units"]
    assert m["shifted"]["notes"]["PVE"] == mocap.PVE_NO_MODEL and m["shifted"]["body_model"] is None
    assert "PVE n/a: no --body-model FILE given" in out                       # the table says why
    args = mocap.parse(["--pred", str(tmp_path / "short.npz"), "--gt", str(tmp_path / "gt.npz")])
    assert mocap.run(args) == 2
    assert "30 frames" in capsys.readouterr().err
    args = mocap.parse(["--pred", str(tmp_path / "pred.npz"), "--gt", str(tmp_path / "gt.npz"),
                          "--body-model", str(tmp_path / "SMPL_MISSING.pkl")])
    assert mocap.run(args) == 2
    assert "SMPL_MISSING.pkl" in capsys.readouterr().err


def _posed_human(T, betas, pose_seed=1, shift=0.0):
    """A moving, bent SMPL-parameter motion (joints from the built-in skeleton: PVE only reads the
    parameters)."""
    h = _human(T, shift=shift)
    rng = np.random.default_rng(pose_seed)
    bp = rng.normal(scale=0.3, size=(1, 23, 3)) * np.linspace(0.2, 1.0, T)[:, None, None]
    return h.replace(body_pose=bp, betas=np.asarray(betas, np.float64))


def test_pve_through_the_body_model(tmp_path, capsys):
    """PVE with --body-model on the random SMPL-layout file of the body tests: 0 for identical motions
    and under a global translation (root-relative), and the hand-computed value for a known shape
    change: in the zero body pose every vertex and the pelvis move rigidly with the root, so a betas
    step delta along shape direction k moves vertex v, relative to the pelvis, by
    delta * (S_k[v] - sum_u J_reg[0, u] S_k[u]), rotated (norm unchanged)."""
    import json

    from pmx.body.model import BodyModel
    from pmx.data.load import save_human
    from test_body import random_model_arrays

    arrays = random_model_arrays()
    np.savez(tmp_path / "tiny_smpl.npz", **arrays)
    body = BodyModel.from_file(tmp_path / "tiny_smpl.npz")
    b0 = np.zeros(10)
    b0[2] = 0.25
    gt = _posed_human(20, b0)
    assert mocap.mesh_pve(body, gt, gt) == 0.0
    assert mocap.mesh_pve(body, gt.replace(transl=gt.transl + [0.1, -0.2, 0.05]), gt) == pytest.approx(0, abs=1e-12)
    assert mocap.mesh_pve(body, _posed_human(20, b0, pose_seed=2), gt) > 0.005      # another pose: an error
    k, delta = 3, 0.5
    b1 = b0.copy()
    b1[k] += delta
    rest_gt, rest_pred = _human(20).replace(betas=b0), _human(20).replace(betas=b1)
    S = arrays["shapedirs"][:, :, k]
    hand = delta * np.linalg.norm(S - arrays["J_regressor"][0] @ S, axis=-1).mean()
    assert mocap.mesh_pve(body, rest_pred, rest_gt) == pytest.approx(hand, rel=1e-9)
    assert mocap.mesh_pve(body, rest_pred, rest_gt, chunk=7) == pytest.approx(hand, rel=1e-9)   # chunking
    # the CLI: the PVE column filled, in mm, no n/a note
    save_human(rest_gt, tmp_path / "gt.npz")
    save_human(rest_pred, tmp_path / "pred.npz")
    args = mocap.parse(["--pred", str(tmp_path / "pred.npz"), "--gt", str(tmp_path / "gt.npz"),
                          "--table", "pose", "--body-model", str(tmp_path / "tiny_smpl.npz"),
                          "--json", str(tmp_path / "m.json")])
    assert mocap.run(args) == 0
    out = capsys.readouterr().out
    m = json.loads((tmp_path / "m.json").read_text())["pred"]
    assert m["si"]["PVE"] == pytest.approx(hand, rel=1e-5) and m["notes"] == {}   # betas stored as float32
    assert m["body_model"].endswith("tiny_smpl.npz)")
    assert f"| {mocap.format_cell(hand * 1000)} |" in out and "n/a" not in out
