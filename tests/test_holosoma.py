"""The holosoma-layout export (``python -m pmx.rl.onnx_export RUN --format holosoma``) run by
holosoma-inference's own robot-side client, ``WholeBodyTrackingPolicy`` (the pinned 0.1.3 of the
``holosoma`` extra, without the Unitree SDK), against the G1 in CPU MuJoCo: ``pmx.eval.holosoma_client``'s
``MujocoRobot`` stands in for the SDK's interface.

Checked: holosoma loads the file as it loads its own (gains, action scales, default pose, Pinocchio
kinematics of the URDF it carries, which agree with MuJoCo's); over 200 control steps on the robot its
actions equal those of pmx's plain ONNX file (``policy.onnx``) fed an observation built here, from the
MuJoCo state and the motion file, with none of pmx's observation code, the reference one step late as
holosoma feeds it; a file whose graph takes its inputs in another order loads just the same and acts
wrong; ``pmx.eval onnx --client holosoma`` runs the same trials (starts, pushes, noise draws) as
``pmx.eval policy``. Needs ``pip install -e '.[holosoma]'`` (``.ci/run`` installs it); skipped without it."""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

import numpy as np
import pytest

holosoma = pytest.importorskip("holosoma_inference", reason="holosoma-inference is not installed: "
                               "pip install -e '.[holosoma]' (the optional extra; .ci/run installs it)")

import mujoco  # noqa: E402
import onnx  # noqa: E402
import onnxruntime as ort  # noqa: E402

from pmx.eval import holosoma_client as hc  # noqa: E402
from pmx.g1 import constants as g1  # noqa: E402
from pmx.rl import onnx_export as ox  # noqa: E402
from pmx.rl.bundle import load_bundle  # noqa: E402

RUN = Path(__file__).resolve().parents[1] / "experiments" / "results" / "handsup_psp_nose_gpu"
STEPS = 200
TORSO = g1.BODY_NAMES.index(g1.ANCHOR_BODY)   # the anchor's row in a motion's body arrays


@pytest.fixture(scope="module")
def bundle():
    return load_bundle(RUN)


@pytest.fixture(scope="module")
def motion():
    from conftest import data_file
    from pmx.motion import load_motion
    return load_motion(data_file("B_HandsUp.csv"), fps=60.0, target_fps=50.0)


@pytest.fixture(scope="module")
def files(tmp_path_factory, bundle):
    """The holosoma file, pmx's plain file of the same bundle, and a holosoma file whose graph takes its
    terms in pmx's order (its metadata, holosoma's)."""
    d = tmp_path_factory.mktemp("holosoma")
    out = {"holosoma": ox.export_onnx(RUN, d / "policy_holosoma.onnx", fmt="holosoma"),
           "pmx": ox.export_onnx(RUN, d / "policy.onnx", fmt="pmx")}
    ref, motion_path, sha = ox.run_reference(bundle, str(RUN))
    wrong = ox.build_beyondmimic_model(bundle, ref, "", motion_path, sha, layout="holosoma",
                                       file_terms=list(bundle.meta["observation_terms"]))
    out["pmx_order"] = d / "pmx_order.onnx"
    onnx.save(wrong, str(out["pmx_order"]))
    return out


def _scene():
    from pmx.g1 import scene
    model = scene.load_model("train")
    return model, mujoco.MjData(model)


def _mat(q):
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, np.float64) / np.linalg.norm(q))
    return m.reshape(3, 3)


def _yaw(rot):
    return float(np.arctan2(rot[1, 0], rot[0, 0]))


def _rz(yaw):
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def observation(data, motion, frame, yaw_robot, yaw_ref, default, last):
    """The policy observation in pmx's layout (docs/observation.md; command, motion_anchor_ori_b,
    base_ang_vel, joint_pos_rel, joint_vel_rel, actions), built from the MuJoCo state and the motion
    file alone: the reference of ``frame``; the anchor orientation of the reference relative to the
    robot's, each with its yaw at the start removed (holosoma's yaw offsets), as the rotation's first
    two columns; the pelvis angular velocity (the free joint's, in its own frame)."""
    rot_robot = _rz(-yaw_robot) @ data.body(g1.ANCHOR_BODY).xmat.reshape(3, 3)
    rot_ref = _rz(-yaw_ref) @ _mat(motion.body_quat_w[frame, TORSO])
    rel = rot_robot.T @ rot_ref
    return np.concatenate([motion.joint_pos[frame], motion.joint_vel[frame], rel[:, 0], rel[:, 1], data.qvel[3:6],
                           data.qpos[7:] - default, data.qvel[6:], last]).astype(np.float32)


def _start(model, data, motion, yaw=0.3):
    """The clip's frame 0 on the robot, turned by ``yaw`` about the vertical (holosoma removes it)."""
    from pmx.motion.kinematics import make_qpos
    mujoco.mj_resetData(model, data)
    q = np.zeros(4)
    mujoco.mju_mulQuat(q, np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]), motion.body_quat_w[0, 0])
    data.qpos[:] = make_qpos(motion.body_pos_w[:1, 0], q[None], motion.joint_pos[:1], model)[0]
    mujoco.mj_forward(model, data)


def drive(path, files, bundle, motion, steps):
    """``steps`` control steps of the robot under holosoma's client running ``path``; at each, the
    client's action beside pmx's plain file's on this test's observation of the same state, with the
    reference holosoma feeds (the previous step's frame) and with the current frame."""
    model, data = _scene()
    client = hc.make_client(path, model, data)
    pmx_file = ort.InferenceSession(str(files["pmx"]), providers=["CPUExecutionProvider"])
    default = np.asarray(bundle.meta["default_joint_pos"])
    _start(model, data, motion)
    yaw_robot, yaw_ref = _yaw(data.body(g1.ANCHOR_BODY).xmat.reshape(3, 3)), _yaw(_mat(motion.body_quat_w[0, TORSO]))
    client.restart()
    last = np.zeros(29, np.float32)
    out = {"holosoma": [], "lagged": [], "current": []}
    for k in range(steps):
        mujoco.mj_forward(model, data)   # the sensors at the current state, as this test reads it
        client.cycle()
        out["holosoma"].append(client.action())
        for key, frame in (("lagged", max(k - 1, 0)), ("current", k)):
            obs = observation(data, motion, frame, yaw_robot, yaw_ref, default, last)
            out[key].append(pmx_file.run(["actions"], {"obs": obs[None]})[0][0])
        last = out["holosoma"][-1]
        for _ in range(int(bundle.meta["n_substeps"])):
            mujoco.mj_step(model, data)
    return {k: np.asarray(v) for k, v in out.items()}, client, data


def test_the_pinned_client_is_installed_without_the_unitree_sdk():
    assert importlib.metadata.version("holosoma-inference") == "0.1.3"
    with pytest.raises(ImportError):
        import unitree_interface  # noqa: F401  (the SDK's binding, holosoma's `unitree` extra)


def test_holosoma_loads_the_file_as_it_loads_its_own(files, bundle):
    """Its loader json-decodes every metadata value; the gains are the bundle's to full precision, the
    action scales its float32s, the default pose and joint order its preset's; the anchor orientation
    from the URDF the file carries (Pinocchio) is MuJoCo's of the same state."""
    model, data = _scene()
    client = hc.make_client(files["holosoma"], model, data)
    np.testing.assert_array_equal(client.onnx_kp, bundle.meta["kp"])
    np.testing.assert_array_equal(client.onnx_kd, bundle.meta["kd"])
    np.testing.assert_array_equal(client.robot_config.motor_kp, bundle.meta["kp"])
    np.testing.assert_array_equal(client.per_joint_policy_action_scale[0],
                                  np.asarray(bundle.meta["action_scale"], np.float32))
    np.testing.assert_allclose(client.default_dof_angles, bundle.meta["default_joint_pos"], atol=1e-7)
    assert list(client.dof_names) == list(bundle.meta["joint_names"]) == list(g1.JOINT_NAMES)
    assert client.obs_buf_dict["actor_obs"].shape == (1, 154)
    rng = np.random.default_rng(0)
    for _ in range(5):
        mujoco.mj_resetData(model, data)
        data.qpos[3:7] = rng.normal(size=4)
        data.qpos[3:7] /= np.linalg.norm(data.qpos[3:7])
        lo, hi = model.jnt_range[1:, 0], model.jnt_range[1:, 1]
        data.qpos[7:] = rng.uniform(lo, hi)
        mujoco.mj_forward(model, data)
        q = client._get_ref_body_orientation_in_world(client.interface.get_low_state())[0]
        np.testing.assert_allclose(_mat(q), data.body(g1.ANCHOR_BODY).xmat.reshape(3, 3), atol=1e-6)


def test_holosomas_actions_are_pmxs_on_an_independent_observation(files, bundle, motion):
    """200 steps of holosoma's client on the MuJoCo G1: its actions equal pmx's plain file fed this
    test's observation with the reference one step late (float32 arithmetic), and differ from it fed
    the current frame (the lag is real); the robot tracks the clip, commanded through the stand-in
    interface with the file's gains."""
    out, client, data = drive(files["holosoma"], files, bundle, motion, STEPS)
    gap = np.abs(out["holosoma"] - out["lagged"]).max()
    assert gap < 2e-5, gap
    assert np.abs(out["holosoma"] - out["current"]).max() > 1e-2
    assert client.interface.commands == STEPS
    kp = client.interface.model.actuator_gainprm[client.interface.actuators, 0]
    np.testing.assert_allclose(kp, bundle.meta["kp"], rtol=1e-12)
    # standing and tracking (measured: the anchor 3.4 cm below the reference's, 0.068 rad mean joint error;
    # training's fall is 0.25 m of anchor height)
    assert abs(data.body(g1.ANCHOR_BODY).xpos[2] - motion.body_pos_w[STEPS, TORSO, 2]) < 0.1
    err = np.abs(data.qpos[7:] - motion.joint_pos[STEPS]).mean()
    assert err < 0.15, err


def test_a_file_whose_graph_takes_another_term_order_loads_and_acts_wrong(files, bundle, motion):
    """Its graph takes pmx's term order, its metadata is holosoma's: holosoma loads it without a word
    and feeds it its own order; the actions are far from the policy's from the first step (measured
    3.5, over 100 from the third) and the robot falls within a second."""
    assert [p.key for p in onnx.load(str(files["pmx_order"])).metadata_props] == \
        [p.key for p in onnx.load(str(files["holosoma"])).metadata_props]
    out, _, data = drive(files["pmx_order"], files, bundle, motion, 50)
    assert np.abs(out["holosoma"][0] - out["lagged"][0]).max() > 1.0
    assert data.body(g1.ANCHOR_BODY).xpos[2] < 0.5


def test_the_evaluator_runs_pmx_eval_policys_trials_through_the_client(files, bundle, motion):
    """``pmx.eval onnx --client holosoma``'s trials start where ``pmx.eval policy``'s start, get the same
    pushes and the same observation noise draws (in the file's order), and track the clip; on the
    states of a noiseless bundle rollout the client's actions are the bundle's fed the reference one
    step late."""
    from pmx.eval.onnx_rollout import action_agreement
    from pmx.eval.rollout import CpuEvaluator, EvalSettings
    settings = EvalSettings(trials=1, seed=4, pushes=True, fca_labels="any")
    ev = hc.HolosomaEvaluator(files["holosoma"], None, settings, align="none")
    ref = CpuEvaluator(bundle, motion, settings)
    np.testing.assert_array_equal(ev.push_kicks(0), ref.push_kicks(0))
    import jax
    key = jax.random.PRNGKey(9)
    np.testing.assert_array_equal(np.asarray(ev._noise_table(key)), np.asarray(ref._noise_table(key)))
    np.testing.assert_array_equal(np.asarray(ev._init(key)[0]), np.asarray(ref._init(key)[0]))
    robot, fell = ev.run_trial(0)
    robot_ref, _ = ref.run_trial(0)
    np.testing.assert_allclose(robot["qpos"][0], robot_ref["qpos"][0], atol=1e-12)
    assert not fell and robot["qpos"].shape[0] == motion.num_frames
    agreement = action_agreement(files["holosoma"], bundle, motion, steps=100, client="holosoma")
    assert agreement["steps"] == 100 and agreement["max_abs"] < 2e-5, agreement


def test_the_command_line_refuses_what_the_client_cannot_do(files, tmp_path, capsys):
    from pmx.eval.__main__ import main
    bm = ox.export_onnx(RUN, tmp_path / "bm.onnx", fmt="beyondmimic")
    for argv, words in [(["--onnx", str(bm)], ["not a holosoma-layout file", str(bm)]),
                        (["--onnx", str(files["holosoma"]), "--reset-action", "zero"], ["--reset-action", "--client pmx"]),
                        (["--onnx", str(files["holosoma"]), "--reference-lag", "1"], ["--reference-lag"])]:
        assert main(["onnx", "--client", "holosoma", *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()[-1]
        assert err.startswith("error:") and all(w in err for w in words), err
