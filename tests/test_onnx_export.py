"""The BeyondMimic-layout ONNX export (``python -m pmx.rl.onnx_export RUN --format beyondmimic``):
the layout motion_tracking_controller loads (inputs, outputs, metadata as BeyondMimic's exporter
writes them), the clip baked in and indexed by ``time_step`` (clamped to the clip), the policy equal
to the bundle's on BeyondMimic's observation layout, and the clip record of new bundles."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest

from pmx import rotations as R
from pmx.rl import onnx_export as ox
from pmx.rl.bundle import file_sha256, load_bundle, save_bundle, tracked_reference
from pmx.g1 import constants as g1
from pmx.sim import observations


RESULTS = Path(__file__).resolve().parents[1] / "experiments" / "results" / "psp_vs_beyondmimic_gpu"
CLIP = "B_HandsUp.csv"
BM_POLICY_TERMS = ["command", "motion_anchor_pos_b", "motion_anchor_ori_b", "base_lin_vel", "base_ang_vel",
                   "joint_pos", "joint_vel", "actions"]   # BeyondMimic's PolicyCfg term names, in order


@pytest.fixture(scope="module")
def clip_path():
    from conftest import data_file
    return data_file(CLIP)


@pytest.fixture(scope="module")
def motion(clip_path):
    from pmx.motion import load_motion
    return load_motion(clip_path, fps=60.0, target_fps=50.0)


@pytest.fixture(scope="module")
def exported(tmp_path_factory, clip_path):
    out = tmp_path_factory.mktemp("bm") / "psp_beyondmimic.onnx"
    path = ox.export_onnx(RESULTS / "psp", out, fmt="beyondmimic", motion=clip_path, input_fps=60.0)
    return path, ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])


def _run(sess, obs, t):
    names = [o.name for o in sess.get_outputs()]
    return dict(zip(names, sess.run(names, {"obs": obs, "time_step": np.array([[t]], np.float32)})))


def test_reference_outputs_are_the_clip_at_the_clamped_time_step(exported, motion):
    _, sess = exported
    ref = tracked_reference(motion, motion.body_names)
    T = motion.num_frames
    assert T == 368
    obs = np.zeros((1, 160), np.float32)
    # time_step 0, inside, the last frame, past the end (clamped to T-1), a fraction (truncated)
    for t, frame in [(0, 0), (1, 1), (57, 57), (200.9, 200), (T - 1, T - 1), (T, T - 1), (T + 25, T - 1), (1e6, T - 1)]:
        out = _run(sess, obs, t)
        for name in ox.BEYONDMIMIC_OUTPUTS[1:]:
            assert out[name].shape == (1,) + ref[name].shape[1:]
            np.testing.assert_array_equal(out[name][0], ref[name][frame], err_msg=f"{name} at time_step {t}")
    # the tables are the tracked bodies of the motion file, world frame, w x y z
    rows = [g1.BODY_NAMES.index(n) for n in g1.TRACKED_BODIES]
    np.testing.assert_array_equal(_run(sess, obs, 123)["body_quat_w"][0], motion.body_quat_w[123, rows])
    np.testing.assert_array_equal(_run(sess, obs, 123)["joint_vel"][0], motion.joint_vel[123])


def test_inputs_outputs_and_metadata_follow_beyondmimic(exported):
    path, sess = exported
    model = onnx.load(str(path))
    assert [o.version for o in model.opset_import] == [ox.BEYONDMIMIC_OPSET] == [11]
    assert [(i.name, i.shape, i.type) for i in sess.get_inputs()] == [
        ("obs", [1, 160], "tensor(float)"), ("time_step", [1, 1], "tensor(float)")]
    assert [(o.name, o.shape) for o in sess.get_outputs()] == [
        ("actions", [1, 29]), ("joint_pos", [1, 29]), ("joint_vel", [1, 29]), ("body_pos_w", [1, 14, 3]),
        ("body_quat_w", [1, 14, 4]), ("body_lin_vel_w", [1, 14, 3]), ("body_ang_vel_w", [1, 14, 3])]
    props = [(p.key, p.value) for p in model.metadata_props]
    keys = [k for k, _ in props]
    assert keys[:len(ox.BEYONDMIMIC_METADATA_KEYS)] == list(ox.BEYONDMIMIC_METADATA_KEYS)
    assert set(keys[len(ox.BEYONDMIMIC_METADATA_KEYS):]) == set(ox.PMX_METADATA_KEYS)
    meta = dict(props)
    bundle = load_bundle(RESULTS / "psp")
    three = re.compile(r"^-?\d+\.\d{3}$")
    for key, exact in [("joint_stiffness", bundle.meta["kp"]), ("joint_damping", bundle.meta["kd"]),
                       ("default_joint_pos", bundle.meta["default_joint_pos"]),
                       ("action_scale", bundle.meta["action_scale"])]:
        cells = meta[key].split(",")
        assert len(cells) == 29 and all(three.match(c) for c in cells), key
        np.testing.assert_allclose([float(c) for c in cells], exact, atol=5e-4 + 1e-9, err_msg=key)
    assert meta["joint_names"].split(",") == list(g1.JOINT_NAMES)
    assert meta["body_names"].split(",") == list(g1.TRACKED_BODIES)
    assert meta["anchor_body_name"] == "torso_link" and meta["command_names"] == "motion"
    assert meta["observation_names"].split(",") == BM_POLICY_TERMS
    assert meta["observation_history_lengths"] == ",".join(["1.000"] * 8)   # ints at 3 decimals, as BeyondMimic
    assert Path(meta["run_path"]) == (RESULTS / "psp").resolve()
    assert meta["pmx_num_frames"] == "368" and float(meta["pmx_fps"]) == 50.0 and meta["pmx_policy"] == "psp"
    assert meta["pmx_motion_sha256"] == file_sha256(meta["pmx_motion"])
    assert "motion_anchor_ori_b" in meta["pmx_observation_notes"]


def test_actions_are_the_bundle_policy_on_beyondmimic_observation_layout(exported):
    _, sess = exported
    bundle = load_bundle(RESULTS / "psp")
    rng = np.random.default_rng(0)
    idx = ox.beyondmimic_to_pmx_index(bundle.meta["observation_terms"])
    for _ in range(3):
        obs_bm = rng.normal(size=(1, 160)).astype(np.float32)
        np.testing.assert_allclose(_run(sess, obs_bm, 5)["actions"], bundle.act(obs_bm[:, idx]), rtol=1e-5, atol=1e-5)
    # the index moves BeyondMimic's 6D ([r00,r01,r10,r11,r20,r21]) to pmx's (R.mat_to_6d) and nothing else
    layout = {n: (a, b) for n, a, b in observations.layout(bundle.meta["observation_terms"])}
    a, b = layout["motion_anchor_ori_b"]
    assert np.array_equal(np.delete(idx, np.arange(a, b)), np.delete(np.arange(160), np.arange(a, b)))
    m = R.quat_to_mat(R.quat_normalize(rng.normal(size=4)))
    bm6 = np.array([m[0, 0], m[0, 1], m[1, 0], m[1, 1], m[2, 0], m[2, 1]])
    np.testing.assert_allclose(bm6[idx[a:b] - a], R.mat_to_6d(m), atol=1e-12)


def test_a_joint_order_export_is_the_same_policy_in_that_order(tmp_path, clip_path, exported, capsys):
    """``joint_order``: the per-joint metadata, the observation's per-joint entries, ``actions`` and the
    ``joint_pos`` / ``joint_vel`` tables in the given order, and the network unchanged: the actions of
    an observation in that order are the default file's actions of the same observation in MuJoCo
    order, permuted the same way, bit for bit (the graph's Gather and last-layer columns absorb it)."""
    order = list(np.random.default_rng(4).permutation(g1.JOINT_NAMES))
    path = ox.export_onnx(RESULTS / "psp", tmp_path / "perm.onnx", fmt="beyondmimic", motion=clip_path,
                          input_fps=60.0, joint_order=order)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    _, base = exported
    meta, base_meta = sess.get_modelmeta().custom_metadata_map, base.get_modelmeta().custom_metadata_map
    perm = [g1.JOINT_NAMES.index(n) for n in order]   # file joint i is MuJoCo joint perm[i]
    assert meta["joint_names"].split(",") == order
    for key in ("joint_stiffness", "joint_damping", "default_joint_pos", "action_scale"):
        assert meta[key].split(",") == [base_meta[key].split(",")[j] for j in perm], key
    # an observation in MuJoCo order and the same one in the file's order (per-joint terms permuted)
    obs = np.random.default_rng(5).normal(size=(1, 160)).astype(np.float32)
    idx = np.arange(160)
    for start in (0, 29, 73, 102, 131):   # command pos, command vel, joint_pos, joint_vel, actions
        idx[start:start + 29] = start + np.array(perm)
    a, b = _run(sess, obs[:, idx], 77), _run(base, obs, 77)
    np.testing.assert_array_equal(a["actions"], b["actions"][:, perm])
    np.testing.assert_array_equal(a["joint_pos"], b["joint_pos"][:, perm])
    np.testing.assert_array_equal(a["joint_vel"], b["joint_vel"][:, perm])
    np.testing.assert_array_equal(a["body_pos_w"], b["body_pos_w"])
    with pytest.raises(ValueError, match=r"unknown \['not_a_joint'\], missing \['left_hip_pitch_joint'\]"):
        ox.export_onnx(RESULTS / "psp", tmp_path / "x.onnx", fmt="beyondmimic", motion=clip_path, input_fps=60.0,
                       joint_order=["not_a_joint"] + list(g1.JOINT_NAMES[1:]))
    assert ox.main([str(RESULTS / "psp"), "--joint-order", ",".join(order)]) == 2
    assert "belong to --format beyondmimic" in capsys.readouterr().err


def _params_of(bundle):
    (k0, b0), (k1, b1) = bundle.layers
    return {"params": {"MLP_0": {"hidden_0": {"kernel": k0, "bias": b0}}, "Dense_0": {"kernel": k1, "bias": b1},
                       "std_param": {"value": bundle.action_std}}}


class _Norm:
    def __init__(self, n):
        self.mean, self.std = {"state": np.zeros(n, np.float32)}, {"state": np.ones(n, np.float32)}


def test_new_bundles_record_their_clip_and_export_without_a_motion_file(tmp_path):
    from pmx.eval.reference_bundle import reference_following_bundle
    from pmx.motion import save as save_motion
    base, motion = reference_following_bundle(tmp_path / "base")
    motion_file = tmp_path / "clip.npz"
    save_motion(motion, motion_file)
    meta = dict(base.meta, motion=str(motion_file), kp=[g1.kp(j) for j in g1.JOINT_NAMES],
                kd=[g1.kd(j) for j in g1.JOINT_NAMES])
    save_bundle(tmp_path / "run" / "policy", _params_of(base), _Norm(160), meta, motion.pressure_offset,
                motion.pressure_offset, reference=motion)
    bundle = load_bundle(tmp_path / "run")
    assert bundle.meta["motion_sha256"] == file_sha256(motion_file)
    assert bundle.meta["reference_body_names"] == list(g1.TRACKED_BODIES)
    rows = [g1.BODY_NAMES.index(n) for n in g1.TRACKED_BODIES]
    np.testing.assert_array_equal(bundle.reference["body_pos_w"], motion.body_pos_w[:, rows])
    np.testing.assert_array_equal(bundle.reference["joint_vel"], motion.joint_vel)
    # what pmx.train_policy passes: the env's MotionRef (device arrays), the same record
    from pmx.sim.commands import motion_ref_from_motion
    from_env = tracked_reference(motion_ref_from_motion(motion))
    for k, a in from_env.items():
        np.testing.assert_array_equal(a, bundle.reference[k])
    path = ox.export_onnx(tmp_path / "run", fmt="beyondmimic")
    assert path == tmp_path / "run" / "policy" / "policy_beyondmimic.onnx"
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    out = _run(sess, np.zeros((1, 160), np.float32), 10 ** 4)
    np.testing.assert_array_equal(out["body_ang_vel_w"][0], motion.body_ang_vel_w[-1, rows])
    # the recorded file is accepted, another file is refused by its hash
    ox.export_onnx(tmp_path / "run", tmp_path / "again.onnx", fmt="beyondmimic", motion=motion_file)
    other = tmp_path / "other.npz"
    save_motion(motion, other)
    other.write_bytes(other.read_bytes() + b"\0")
    with pytest.raises(ValueError, match="not the run's motion"):
        ox.export_onnx(tmp_path / "run", tmp_path / "x.onnx", fmt="beyondmimic", motion=other)


def test_cli_errors_name_the_problem(tmp_path, capsys, clip_path):
    run = str(RESULTS / "psp")
    assert ox.main([run, "--format", "beyondmimic", "--out", str(tmp_path / "a.onnx")]) == 2
    assert "does not record its clip" in capsys.readouterr().err and not (tmp_path / "a.onnx").exists()
    assert ox.main([run, "--format", "beyondmimic", "--clip", "B_HandsUp", "--out", str(tmp_path / "b.onnx")]) == 2
    assert "single-clip run" in capsys.readouterr().err
    assert ox.main([run, "--format", "beyondmimic", "--motion", str(clip_path), "--input-fps", "50",
                    "--out", str(tmp_path / "c.onnx")]) == 2
    assert "the run was trained on 368" in capsys.readouterr().err
    assert ox.main([run, "--motion", str(clip_path)]) == 2
    assert "belong to --format beyondmimic" in capsys.readouterr().err


def test_library_bundle_pads_o_ref_and_exports_any_clip(tmp_path, capsys):
    """A motion-library bundle: o_ref rows (C, T_max) padded by each clip's last value, the library
    record in policy.json; the BeyondMimic ONNX bakes the first clip by default (from the bundle),
    ``--clip`` another (loaded from its recorded source, checked by content hash), and an unknown
    name is an error listing the clips. The exported file runs on its single clip."""
    from pmx.eval.reference_bundle import reference_following_bundle
    from pmx.motion import save as save_motion
    from pmx.motion.library import MotionLibrary, clip_sha256
    base, motion = reference_following_bundle(tmp_path / "base")
    short = motion.replace(**{k: getattr(motion, k)[:40] for k in (
        "joint_pos", "joint_vel", "body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w",
        "pressure_offset", "foot_contact")})
    files = [tmp_path / "long.npz", tmp_path / "short.npz"]
    save_motion(motion, files[0])
    save_motion(short, files[1])
    lib = MotionLibrary(names=("long", "short"), motions=(motion, short), sources=tuple(str(f) for f in files),
                        hashes=(clip_sha256(motion), clip_sha256(short)))
    t = motion.num_frames
    o = np.stack([motion.pressure_offset, np.concatenate([short.pressure_offset, np.full(t - 40, 7.0)])])
    meta = dict(base.meta, motion=[str(f) for f in files], library=lib.record(), reference_clip="long",
                kp=[g1.kp(j) for j in g1.JOINT_NAMES], kd=[g1.kd(j) for j in g1.JOINT_NAMES])
    save_bundle(tmp_path / "run" / "policy", _params_of(base), _Norm(160), meta, o, o + 0.0, reference=motion)
    bundle = load_bundle(tmp_path / "run")
    assert bundle.o_ref.shape == (2, t) and bundle.meta["library"]["clips"][1]["frames"] == 40
    np.testing.assert_array_equal(bundle.o_ref[1, 40:], short.pressure_offset[-1])   # not the 7.0 given
    np.testing.assert_array_equal(bundle.o_ref_human[0], motion.pressure_offset)
    rows = [g1.BODY_NAMES.index(n) for n in g1.TRACKED_BODIES]
    first = ox.export_onnx(tmp_path / "run", tmp_path / "long.onnx", fmt="beyondmimic")
    other = ox.export_onnx(tmp_path / "run", tmp_path / "short.onnx", fmt="beyondmimic", clip="short")
    for path, clip in ((first, motion), (other, short)):
        sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        assert sess.get_modelmeta().custom_metadata_map["pmx_num_frames"] == str(clip.num_frames)
        out = _run(sess, np.zeros((1, 160), np.float32), 10 ** 4)       # clamped to the clip's last frame
        np.testing.assert_array_equal(out["body_pos_w"][0], clip.body_pos_w[-1, rows])
    assert ox.main([str(tmp_path / "run"), "--format", "beyondmimic", "--clip", "nope",
                    "--out", str(tmp_path / "n.onnx")]) == 2
    assert "'nope' is not a clip of the run's motion library; its 2 clips: long, short" in capsys.readouterr().err
    save_motion(short.replace(joint_pos=short.joint_pos + 0.01), files[1])   # the source changed since
    with pytest.raises(ValueError, match="not the run's clip 'short'"):
        ox.export_onnx(tmp_path / "run", tmp_path / "x.onnx", fmt="beyondmimic", clip="short")
