"""The evaluation video's default camera follows the robot and frames it whole, feet to raised hands,
at the default video size, for every clip in tests/data (``pmx.eval.video.robot_cameras``).

Each clip is replayed kinematically (its root pose and joint angles through MuJoCo's forward
kinematics in the render scene, no policy). The robot's extent is taken here from the meshes
themselves: the box of each drawn mesh geom's own vertices (``mesh_vert``, in the geom's frame),
every corner in the world at every frame, projected through the camera's pose (``FreeCamera.pose``,
checked against MuJoCo's own camera in ``test_eval.py``) and the pinhole of the render's field of
view. A few frames are also rendered small with MuJoCo's segmentation pass: no robot pixel touches
the image border and the robot spans most of the image height."""

from __future__ import annotations

import inspect

import mujoco
import numpy as np
import pytest

from pmx.control_rate import CONTROL_FPS
from pmx.eval.video import FreeCamera, render_frames, robot_cameras
from pmx.g1 import scene as g1_scene
from pmx.motion import default_motion, load_motion
from pmx.motion.kinematics import make_qpos

WIDTH = inspect.signature(render_frames).parameters["width"].default
HEIGHT = inspect.signature(render_frames).parameters["height"].default
# every G1 motion in tests/data (tests/data/README.md), and the CMU clip retargeted (the BVH and the
# ASF/AMC pair are the same trial, 01_01: one retarget stands for both), and the bundled default
ROBOT_CLIPS = (("B_HandsUp.csv", 60.0), ("B_HandsUp_training.npz", None),
               ("holosoma_sub3_largebox_003_mj_40-80.npz", None))
CLIPS = [name for name, _ in ROBOT_CLIPS] + ["01_01.bvh.gz (retargeted)", "default_motion"]


@pytest.fixture(scope="module")
def model():
    return g1_scene.load_model("render")


@pytest.fixture(scope="module")
def qpos_of():
    from conftest import data_file
    cache = {}

    def get(name):
        if name not in cache:
            if name == "default_motion":
                m = default_motion()
            elif name.startswith("01_01.bvh.gz"):
                from pmx.data.load import load_human
                from pmx.retarget import retarget
                from pmx.retarget.config import RetargetConfig
                m, _ = retarget(load_human(data_file("01_01.bvh.gz")), RetargetConfig())
            else:
                fps = dict(ROBOT_CLIPS)[name]
                m = load_motion(data_file(name), fps=fps, target_fps=CONTROL_FPS)
            assert m.fps == CONTROL_FPS
            cache[name] = make_qpos(m.body_pos_w[:, 0], m.body_quat_w[:, 0], m.joint_pos)
        return cache[name]
    return get


def mesh_box_corners(model, qpos) -> np.ndarray:
    """(T, 8 G, 3): the corners of the box of each drawn robot mesh geom's vertices, in the world."""
    shown = np.asarray(mujoco.MjvOption().geomgroup, bool)
    geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] > 0 and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH
             and shown[model.geom_group[g]]]
    corners = []
    for g in geoms:
        mesh = model.geom_dataid[g]
        v = model.mesh_vert[model.mesh_vertadr[mesh]:model.mesh_vertadr[mesh] + model.mesh_vertnum[mesh]]
        lo, hi = v.min(0), v.max(0)
        corners.append(np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]))
    data = mujoco.MjData(model)
    out = []
    for q in qpos:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        out.append(np.concatenate([data.geom_xpos[g] + c @ data.geom_xmat[g].reshape(3, 3).T
                                   for g, c in zip(geoms, corners)]))
    return np.stack(out)


def project(cam: FreeCamera, t: int, points: np.ndarray, width: int, height: int) -> np.ndarray:
    """(N, 3) pixel column, row and depth of world ``points`` in frame ``t``'s image."""
    pos, rot = cam.pose(t)
    x = (points - pos) @ rot.T
    f = 0.5 * height / np.tan(0.5 * np.deg2rad(cam.fovy_deg))
    return np.stack([0.5 * width + f * x[:, 0] / x[:, 2], 0.5 * height + f * x[:, 1] / x[:, 2], x[:, 2]], -1)


@pytest.mark.parametrize("clip", CLIPS)
def test_default_camera_frames_the_robot_whole(clip, model, qpos_of):
    """Every corner of the robot's mesh boxes at every frame lies in front of the camera and inside
    the default-size image; the robot's height at its tallest frame fills most of the image (it is
    framed, not far away); the camera follows the robot (its look-at point stays within 0.5 m of the
    pelvis horizontally on a clip that travels)."""
    qpos = qpos_of(clip)
    policy = qpos.copy()
    policy[len(policy) // 2:, :2] += 0.3    # a policy side that drifts from its reference
    cams = robot_cameras([policy, qpos], WIDTH, HEIGHT, CONTROL_FPS)
    assert len(cams) == 2 and cams[0].distance == cams[1].distance
    tallest = 0.0
    for cam, seq in zip(cams, (policy, qpos)):
        corners = mesh_box_corners(model, seq)
        for t in range(seq.shape[0]):
            px = project(cam, t, corners[t], WIDTH, HEIGHT)
            assert px[:, 2].min() > 0.1, (clip, t)
            assert px[:, 0].min() >= 0 and px[:, 0].max() <= WIDTH, (clip, t, px[:, 0].min(), px[:, 0].max())
            assert px[:, 1].min() >= 0 and px[:, 1].max() <= HEIGHT, (clip, t, px[:, 1].min(), px[:, 1].max())
            tallest = max(tallest, px[:, 1].max() - px[:, 1].min())
        lag = np.linalg.norm(np.stack([cam.lookat_at(t)[:2] for t in range(seq.shape[0])]) - seq[:, :2], axis=1)
        travel = np.linalg.norm(seq[:, :2] - seq[:1, :2], axis=1).max()
        assert lag.max() < 0.5 or travel < 0.5, (clip, lag.max(), travel)
    assert tallest > 0.6 * HEIGHT, (clip, tallest)


@pytest.mark.parametrize("clip", ["B_HandsUp.csv", "01_01.bvh.gz (retargeted)"])
def test_rendered_robot_stays_off_the_image_border(clip, model, qpos_of):
    """MuJoCo's own render (segmentation pass, a 4:3 image of 160 x 120: the default's aspect, so
    the same framing) at the frames where the robot reaches highest and where its hands are farthest
    apart: no robot pixel in the outermost row or column, and the robot spans over half the height."""
    qpos = qpos_of(clip)
    cam = robot_cameras([qpos], WIDTH, HEIGHT, CONTROL_FPS)[0]
    corners = mesh_box_corners(model, qpos)
    frames = {int(np.argmax(corners[..., 2].max(1))), int(np.argmax(np.ptp(corners[..., 0], 1) + np.ptp(corners[..., 1], 1)))}
    w, h = 160, 120
    model.vis.global_.fovy = cam.fovy_deg
    data = mujoco.MjData(model)
    with mujoco.Renderer(model, height=h, width=w) as renderer:
        renderer.enable_segmentation_rendering()
        for t in sorted(frames):
            data.qpos[:] = qpos[t]
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=cam.mjv_camera(t))
            seg = renderer.render()
            robot = (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & (model.geom_bodyid[np.maximum(seg[..., 0], 0)] > 0)
            assert robot.any(), (clip, t)
            border = np.concatenate([robot[0], robot[-1], robot[:, 0], robot[:, -1]])
            assert not border.any(), (clip, t)
            rows = np.flatnonzero(robot.any(axis=1))
            assert rows[-1] - rows[0] > 0.5 * h, (clip, t, rows[0], rows[-1])


def test_video_still_is_the_videos_frame_where_the_reference_reaches_highest(tmp_path, model, qpos_of, capsys):
    """``pmx.eval policy --video-still`` writes one PNG, both sides at the requested size, of the
    instant the reference's meshes reach highest (B_HandsUp's raised hand), and refuses another
    suffix naming the flag."""
    from PIL import Image

    from conftest import data_file
    from pmx.eval.__main__ import main
    from pmx.eval.reference_bundle import reference_following_bundle
    reference_following_bundle(tmp_path / "run" / "policy")
    still = tmp_path / "still.png"
    args = ["policy", "--run", str(tmp_path / "run"), "--motion", str(data_file("B_HandsUp.csv")), "--input-fps", "60",
            "--trials", "1", "--quiet", "--no-stop-on-fall", "--json", str(tmp_path / "r.json"),
            "--video-width", "160", "--video-height", "120"]
    assert main(args + ["--video-still", str(tmp_path / "still.jpg")]) == 2
    assert "--video-still must end in .png" in capsys.readouterr().err
    assert main(args + ["--video-still", str(still)]) == 0
    t = int(np.argmax(mesh_box_corners(model, qpos_of("B_HandsUp.csv"))[..., 2].max(axis=1)))
    assert 1.0 < t / CONTROL_FPS < 5.0
    assert f"at t {t / CONTROL_FPS:.2f} s, where the reference reaches highest -> {still}" in capsys.readouterr().out
    with Image.open(still) as img:
        assert img.size == (320, 120) and img.format == "PNG"
        assert np.asarray(img).std() > 1.0
