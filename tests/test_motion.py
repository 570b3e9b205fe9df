"""Tests of pmx.motion: file format, readers, resampling, FK, contacts, synthetic default, CLI."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from pmx import finite_diff, pressure, rotations
from pmx import resample
from pmx.motion import build, contacts, kinematics, readers, synthetic
from pmx.motion.format import BEYONDMIMIC_KEYS, Motion, MotionFileError, load
from pmx.g1 import constants as g1

REPO = __import__("pathlib").Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def default():
    return synthetic.default_motion()


def _payload(motion: Motion) -> dict:
    """The arrays ``save`` writes, as a dict one can tamper with."""
    return {
        "fps": np.asarray([motion.fps]), "joint_pos": motion.joint_pos, "joint_vel": motion.joint_vel,
        "body_pos_w": motion.body_pos_w, "body_quat_w": motion.body_quat_w,
        "body_lin_vel_w": motion.body_lin_vel_w, "body_ang_vel_w": motion.body_ang_vel_w,
        "joint_names": np.asarray(motion.joint_names), "body_names": np.asarray(motion.body_names),
        "pressure_offset": motion.pressure_offset, "foot_contact": motion.foot_contact,
        "metadata": np.asarray(json.dumps(motion.metadata)),
    }


def _assert_same(a: Motion, b: Motion) -> None:
    assert a.fps == b.fps
    assert a.joint_names == b.joint_names and a.body_names == b.body_names
    for key in ("joint_pos", "joint_vel", "body_pos_w", "body_quat_w", "body_lin_vel_w",
                "body_ang_vel_w", "pressure_offset", "foot_contact"):
        x, y = getattr(a, key), getattr(b, key)
        assert x.dtype == y.dtype and np.array_equal(x, y), key


def _write_csv(path, rows) -> None:
    path.write_text("\n".join(",".join(str(v) for v in r) for r in rows) + "\n")


def _csv_rows(n=5):
    rows = []
    for i in range(n):
        rows.append([0.01 * i, 0.0, 0.79, 0.0, 0.0, 0.0, 1.0] + [0.001 * i] * g1.NUM_JOINTS)
    return rows


# ------------------------------------------------------------------------------------ file format

def test_save_load_round_trip_exact(default, tmp_path):
    path = default.save(tmp_path / "m.npz")
    back = load(path)
    _assert_same(default, back)
    assert back.metadata == json.loads(json.dumps(default.metadata))
    assert np.load(path)["fps"].shape == (1,)
    assert not list(tmp_path.glob(".*tmp*"))  # the atomic write left no temporary file


def test_load_reorders_joints_and_bodies_by_name(default, tmp_path):
    rng = np.random.default_rng(0)
    jperm = rng.permutation(g1.NUM_JOINTS)
    bperm = rng.permutation(len(g1.BODY_NAMES))
    p = _payload(default)
    for k in ("joint_pos", "joint_vel"):
        p[k] = p[k][:, jperm]
    for k in ("body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w"):
        p[k] = p[k][:, bperm]
    p["joint_names"] = p["joint_names"][jperm]
    p["body_names"] = p["body_names"][bperm]
    np.savez(tmp_path / "shuffled.npz", **p)
    _assert_same(default, load(tmp_path / "shuffled.npz"))


def test_beyondmimic_npz_without_pmx_keys_loads(default, tmp_path):
    p = {k: v for k, v in _payload(default).items() if k in BEYONDMIMIC_KEYS}
    np.savez(tmp_path / "bm.npz", **p)
    m = load(tmp_path / "bm.npz")
    assert m.metadata["pressure_source"] == "geometry"
    assert set(m.metadata["derived"]) == {"pressure_offset", "foot_contact"}
    assert "body_order" in m.metadata and "joint_order" in m.metadata
    assert m.metadata["fk_body_pos_max_error_m"] < 1e-5
    np.testing.assert_array_equal(m.foot_contact, default.foot_contact)
    np.testing.assert_allclose(m.pressure_offset, default.pressure_offset, atol=1e-4)


@pytest.mark.parametrize("tamper, expected", [
    (lambda p: p.pop("body_quat_w"), "missing keys ['body_quat_w']"),
    (lambda p: p.pop("fps"), "fps missing"),
    (lambda p: p.update(fps=np.asarray([0.0])), "fps must be a positive number"),
    (lambda p: p.update(joint_vel=p["joint_vel"][:-1]), "joint_vel has shape"),
    (lambda p: p.update(body_lin_vel_w=p["body_lin_vel_w"][:, :-1]), "body_lin_vel_w has shape"),
    (lambda p: p.update(joint_pos=p["joint_pos"][:, :28]), "joint_pos has shape"),
    (lambda p: p.update(joint_names=np.asarray(["foo_joint"] + list(g1.JOINT_NAMES[1:]))),
     "unknown joint names ['foo_joint']"),
    (lambda p: p.update(body_names=np.asarray(["head_link"] + list(g1.BODY_NAMES[1:]))),
     "unknown body names ['head_link']"),
    (lambda p: p.update(body_pos_w=np.where(np.arange(3) == 1, np.nan, p["body_pos_w"])), "non-finite"),
    (lambda p: p.update(body_quat_w=p["body_quat_w"] * 1.1), "body_quat_w is not unit"),
    (lambda p: p.update(metadata=np.asarray("{not json")), "metadata is not JSON"),
])
def test_load_errors_name_file_and_problem(default, tmp_path, tamper, expected):
    p = _payload(default)
    tamper(p)
    path = tmp_path / "bad.npz"
    np.savez(path, **p)
    with pytest.raises(MotionFileError) as err:
        load(path)
    assert str(path) in str(err.value) and expected in str(err.value)


def test_load_missing_file_and_garbage(tmp_path):
    with pytest.raises(MotionFileError, match="no such file"):
        load(tmp_path / "absent.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(MotionFileError, match=r"junk.npz: not an \.npz archive"):
        load(tmp_path / "junk.npz")


# ------------------------------------------------------------------------------------ CSV reader

def test_read_unitree_csv_converts_quaternion_to_w_first(tmp_path):
    rows = _csv_rows(3)
    s = np.sqrt(0.5)
    rows[1][3:7] = [0.0, 0.0, s, s]  # x y z w: 90 deg about z
    _write_csv(tmp_path / "a.csv", rows)
    traj = readers.read_unitree_csv(tmp_path / "a.csv", fps=60)
    assert traj.root_pos.shape == (3, 3) and traj.joint_pos.shape == (3, 29)
    np.testing.assert_allclose(traj.root_quat[0], [1, 0, 0, 0])
    np.testing.assert_allclose(traj.root_quat[1], [s, 0, 0, s])


@pytest.mark.parametrize("edit, expected", [
    (lambda r: r[1].pop(), "line 2: 35 columns, expected 36"),
    (lambda r: r[2].__setitem__(10, "nan"), "line 3, column 11: non-finite"),
    (lambda r: r[0].__setitem__(4, "abc"), "line 1, column 5: not a number: 'abc'"),
    (lambda r: r[0].__setitem__(6, 0.0), "line 1: root quaternion norm"),
])
def test_csv_errors_name_file_and_line(tmp_path, edit, expected):
    rows = _csv_rows()
    edit(rows)
    path = tmp_path / "bad.csv"
    _write_csv(path, rows)
    with pytest.raises(MotionFileError) as err:
        readers.load_motion(path, fps=60)
    assert str(err.value).startswith(f"{path}: ") and expected in str(err.value)


def test_csv_without_fps_is_an_error(tmp_path):
    path = tmp_path / "a.csv"
    _write_csv(path, _csv_rows())
    with pytest.raises(MotionFileError, match=r"a\.csv: fps missing"):
        readers.load_motion(path)


# ------------------------------------------------------------------------------------ resampling

def test_resample_constant_joint_velocity_60_to_50():
    fps, n = 60.0, 61
    t = np.arange(n) / fps
    rate = np.linspace(-1.0, 1.0, g1.NUM_JOINTS)
    joints = 0.1 + rate * t[:, None]
    out = resample.resample_linear(joints, fps, 50.0)
    t50 = np.arange(51) / 50.0
    assert out.shape == (51, 29)  # last frame at 1.0 s = the source duration
    np.testing.assert_allclose(out, 0.1 + rate * t50[:, None], atol=1e-12)
    np.testing.assert_allclose(finite_diff.velocity(out, 50.0), np.broadcast_to(rate, out.shape), atol=1e-9)
    # the same through the full builder (FK, float32 storage)
    root_pos = np.tile([0.0, 0.0, 0.8], (n, 1))
    root_quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    m = build.motion_from_trajectory(root_pos, root_quat, joints, fps=fps, target_fps=50.0)
    assert m.fps == 50.0 and m.num_frames == 51
    np.testing.assert_allclose(m.joint_pos, 0.1 + rate * t50[:, None], atol=1e-6)
    np.testing.assert_allclose(m.joint_vel, np.broadcast_to(rate, m.joint_vel.shape), atol=1e-4)


def test_resample_keeps_last_frame_inside_source_duration():
    assert resample.target_frame_count(442, 60.0, 50.0) == 368  # 7.35 s -> frames up to 7.34 s
    assert resample.target_frame_count(61, 60.0, 50.0) == 51


def test_slerp_constant_rate_yaw():
    fps, omega, n = 60.0, 6.0, 31  # 0.1 rad per source frame: a real slerp, not the nlerp shortcut
    yaw = omega * np.arange(n) / fps
    quat = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=-1)
    out = resample.resample_slerp(quat, fps, 50.0)
    t50 = np.arange(out.shape[0]) / 50.0
    got = 2.0 * np.arctan2(out[:, 3], out[:, 0])
    np.testing.assert_allclose(got, omega * t50, atol=1e-12)
    w = finite_diff.angular_velocity(out, 50.0)
    np.testing.assert_allclose(w, np.broadcast_to([0.0, 0.0, omega], w.shape), atol=1e-9)


def test_nearest_resampling_does_not_invent_offsets():
    offset = np.asarray([0.5, 0.5, 2.0, 2.0, 2.0, 0.0, 0.0, 0.3], dtype=np.float32)
    out = resample.resample_nearest(offset, 60.0, 50.0)
    assert set(out.tolist()) <= set(offset.tolist())


def test_resample_motion_carries_pressure(default):
    m = build.resample_motion(default, 30.0)
    assert m.fps == 30.0 and m.num_frames == resample.target_frame_count(default.num_frames, 50.0, 30.0)
    assert set(np.unique(m.pressure_offset)) <= set(np.unique(default.pressure_offset))
    assert m.metadata["pressure_source"] == "geometry"


# ------------------------------------------------------------------------------------ kinematics

def test_fk_matches_beyondmimic_npz(real_data):
    """The CSV's FK on the pmx model against the dataset's own npz of the same clip.

    Tolerance 1e-4 m: the npz stores float32 (1e-7 m at 1 m) and both come from the same 6-decimal
    CSV, so matching kinematics agree to a few micrometres (measured: 1.6e-6 m); a wrong link offset,
    axis or joint order moves some body by millimetres or more.
    """
    csv = real_data("B_HandsUp.csv")
    ref = np.load(real_data("B_HandsUp_training.npz"))
    m = readers.load_motion(csv, fps=60.0)  # no resampling
    assert m.fps == 60.0 and m.num_frames == 442
    n = ref["body_pos_w"].shape[0]  # 441: the dataset drops the last frame
    err = np.abs(m.body_pos_w[:n] - ref["body_pos_w"]).max()
    print(f"max body position error vs npz: {err:.3e} m")
    assert err < 1e-4
    qerr = rotations.quat_error_angle(m.body_quat_w[:n].astype(np.float64), ref["body_quat_w"].astype(np.float64))
    assert qerr.max() < 1e-4
    np.testing.assert_allclose(m.joint_pos[:n], ref["joint_pos"], atol=1e-5)
    # the npz's velocities are np.gradient of its (truncated) frames, as ours
    np.testing.assert_allclose(finite_diff.velocity(m.joint_pos[:n], 60.0), ref["joint_vel"], atol=1e-3)


def test_beyondmimic_file_from_dataset_loads(real_data):
    m = load(real_data("B_HandsUp_training.npz"))
    assert m.num_frames == 441 and m.metadata["pressure_source"] == "geometry"
    assert m.metadata["fk_body_pos_max_error_m"] < 1e-4
    assert m.foot_contact.mean() > 0.9


# ------------------------------------------------------------------------------------ contacts

def test_default_motion_contacts_and_offset(default):
    c, o = default.foot_contact, default.pressure_offset
    assert default.fps == 50.0 and default.num_frames == 301
    assert c.mean(axis=0).min() > 0.8
    both = c[:, 0] & c[:, 1]
    assert np.all((o[both] > 0.0) & (o[both] < 1.0))
    left_only = c[:, 0] & ~c[:, 1]
    assert left_only.sum() >= 10  # the lift of the right foot
    np.testing.assert_allclose(o[left_only], 0.0, atol=1e-5)
    assert not np.any(~c[:, 0] & ~c[:, 1])
    assert default.metadata["pressure_source"] == "geometry"
    assert default.metadata["contact_height_threshold_m"] == contacts.ContactConfig().height_threshold


def test_human_pressure_is_kept_and_resampled_by_nearest_frame():
    n = 13
    t = np.arange(n) / 60.0
    root_pos = np.stack([0 * t, 0 * t, 0.8 + 0 * t], axis=-1)
    root_quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    offset = np.where(np.arange(n) < 6, 0.3, 2.0).astype(np.float32)  # stance, then flight
    contact = np.stack([np.arange(n) < 6] * 2, axis=-1)
    m = build.motion_from_trajectory(root_pos, root_quat, np.zeros((n, 29)), fps=60.0, target_fps=50.0,
                                     pressure_offset=offset, foot_contact=contact)
    assert m.metadata["pressure_source"] == "human"
    np.testing.assert_array_equal(m.pressure_offset, np.float32([0.3] * 5 + [2.0] * 6))  # frame 5 (0.1 s) -> src 6
    np.testing.assert_array_equal(m.foot_contact[:, 0], [True] * 5 + [False] * 6)


def test_default_motion_starts_in_default_pose():
    m = synthetic.default_motion(duration=1.0, fps=25.0)
    assert m.num_frames == 26 and m.duration == pytest.approx(1.0)
    np.testing.assert_allclose(m.joint_pos[0], [g1.DEFAULT_JOINT_POS[j] for j in g1.JOINT_NAMES], atol=1e-6)
    from pmx.g1 import scene as g1_scene
    np.testing.assert_allclose(m.body_pos_w[0, 0], g1_scene.default_qpos(kinematics.train_model())[:3], atol=1e-6)


def test_default_motion_feet_planted_and_on_floor(default):
    kin = build.motion_kinematics(default)
    np.testing.assert_allclose(default.body_pos_w, kin.body_pos_w, atol=1e-6)
    sole = kin.sole_pos_w
    for k in range(2):
        planted = default.foot_contact[:, k]
        slide = np.abs(sole[planted, k, :, :2] - sole[0, k, :, :2]).max()
        assert slide < 0.005
    bottom = kinematics.sole_bottom_height(sole)
    assert abs(bottom[0].min()) < 1e-6  # starts with the soles on the floor
    assert bottom[:, 0].max() < 1e-4 and 0.05 < bottom[:, 1].max() < 0.07  # the right foot lifts


def test_derived_offset_single_and_flight():
    # Two feet, 4 spheres each, one frame each: both down, left only, right only, airborne.
    base = np.zeros((4, 2, 4, 3))
    base[..., 1] = np.asarray([0.1, -0.1])[None, :, None]
    base[..., 2] = g1.SOLE_RADIUS
    base[1, 1, :, 2] += 0.1
    base[2, 0, :, 2] += 0.1
    base[3, :, :, 2] += 0.1  # ground = lowest sole point over the clip = 0 (frame 0)
    com = np.zeros((4, 3))
    com[0, 1] = 0.05  # nearer the left foot: right share 0.25
    contact = np.asarray([[True, True], [True, False], [False, True], [False, False]])
    _, offset, meta = contacts.derive_contacts(base, com, fps=50.0, foot_contact=contact)
    np.testing.assert_allclose(offset, pressure.pressure_offset(np.asarray([0.75, 1, 0, 0]),
                                                                np.asarray([0.25, 0, 1, 0])), rtol=1e-6)
    assert offset[3] == pytest.approx(2.0)
    geo, ground = contacts.foot_contact_from_soles(base, fps=50.0)  # vertical moves only: speed 0
    np.testing.assert_array_equal(geo, contact)
    assert ground == pytest.approx(0.0)
    assert meta["pressure_source"] == "geometry"


# ------------------------------------------------------------------------------------ CLI

def _cli(*args):
    return subprocess.run([sys.executable, "-m", "pmx.motion", *map(str, args)], capture_output=True,
                          text=True, cwd=REPO, timeout=120)


def test_cli_default_and_info_json(tmp_path):
    out = tmp_path / "new" / "folder" / "default.npz"   # missing folders are created, as --help says
    r = _cli("default", "--out", out)
    assert r.returncode == 0, r.stderr
    assert "parent folders are created" in _cli("default", "--help").stdout
    r = _cli("info", out, "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["frames"] == 301 and s["fps"] == 50.0 and s["joints"] == 29
    assert s["pressure_source"] == "geometry"
    assert s["joint_limit_violations"]["count"] == 0
    assert abs(s["lowest_foot_height_m"]) < 1e-4
    # the default motion keeps its feet flat on the floor most of the time (the right foot is lifted
    # for about 20 % of it): lowest and highest sole points both at the floor, as medians
    for side in ("left", "right"):
        h = s["sole_height_median_m"][side]
        assert abs(h["lowest"]) < 1e-3 and abs(h["highest"]) < 2e-3, (side, h)
    assert s["pressure_offset"]["single_left"] > 0.03 and s["pressure_offset"]["double_support"] > 0.8
    assert s["airborne_fraction"] == 0.0


def test_cli_convert_csv(real_data, tmp_path):
    csv = real_data("B_HandsUp.csv")
    out = tmp_path / "hands_up.npz"
    r = _cli("convert", csv)
    assert r.returncode == 2  # argparse: --out is required
    r = _cli("convert", csv, "--out", out)
    assert r.returncode == 2 and r.stderr.strip() == f"error: {csv}: fps missing: a Unitree CSV has no " \
        "frame rate; pass fps (CLI: --input-fps, e.g. 60 for G1 Moves)"
    assert "Traceback" not in r.stderr
    r = _cli("convert", csv, "--out", out, "--fps", 50, "--input-fps", 60)
    assert r.returncode == 0, r.stderr
    m = load(out)
    assert m.fps == 50.0 and m.num_frames == 368
    assert m.metadata["source_format"] == "unitree_csv" and m.metadata["resampled_from_fps"] == 60.0
    src = readers.load_motion(csv, fps=60.0)
    # frame 5 at 50 Hz is t = 0.1 s = source frame 6
    np.testing.assert_allclose(m.joint_pos[5], src.joint_pos[6], atol=1e-6)
    np.testing.assert_allclose(m.body_pos_w[5], src.body_pos_w[6], atol=1e-6)


def test_cli_error_on_bad_file(tmp_path):
    bad = tmp_path / "bad.csv"
    _write_csv(bad, [[1.0, 2.0]])
    r = _cli("info", bad, "--input-fps", 60)
    assert r.returncode == 2 and r.stderr.startswith(f"error: {bad}: line 1: 2 columns")
