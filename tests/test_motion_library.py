"""Tests of motion libraries (pmx.motion.library), the qpos-layout npz reader and `convert` of a
library. CPU only, no MJX: FK through CPU MuJoCo on short clips."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pmx import rotations
from pmx.control_rate import CONTROL_FPS, CTRL_DT
from pmx.g1 import constants as g1
from pmx.motion import __main__ as motion_cli
from pmx.motion import load, readers
from pmx.motion.format import MotionFileError
from pmx.motion.library import (MotionLibrary, MotionLibraryError, clip_sha256, float32_clip_sha256, load_library,
                                motion_files)

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def hands_up():
    """B_HandsUp.csv (G1 Moves, 60 fps) as read: root + joints, and the full Motion at 60 fps."""
    from conftest import data_file
    csv = data_file("B_HandsUp.csv")
    return csv, readers.read_unitree_csv(csv, 60.0), readers.load_motion(csv, fps=60.0)


def _qpos_payload(traj, motion, rng, frames=None, extra_bodies=("world", "head_link")):
    """A qpos-layout npz as holosoma writes it: qpos (root xyz, quat wxyz, joints) in float32, joints
    in a shuffled column order named by joint_names, the bodies of a larger model in a shuffled order
    named by body_names (pmx's 30 bodies plus others pmx does not have)."""
    n = traj.joint_pos.shape[0] if frames is None else frames
    jperm = rng.permutation(g1.NUM_JOINTS)
    qpos = np.concatenate([traj.root_pos[:n], traj.root_quat[:n], traj.joint_pos[:n, jperm]], axis=1)
    names = list(g1.BODY_NAMES) + list(extra_bodies)
    bperm = rng.permutation(len(names))
    pos = np.concatenate([motion.body_pos_w[:n], np.zeros((n, len(extra_bodies), 3))], axis=1)
    quat = np.concatenate([motion.body_quat_w[:n], np.tile([1.0, 0, 0, 0], (n, len(extra_bodies), 1))], axis=1)
    return {
        "fps": np.asarray([motion.fps]),
        "joint_pos": qpos.astype(np.float32),
        "joint_vel": np.zeros((n, 6 + g1.NUM_JOINTS), np.float32),
        "joint_names": np.asarray(g1.JOINT_NAMES)[jperm],
        "body_names": np.asarray(names)[bperm],
        "body_pos_w": pos[:, bperm].astype(np.float32),
        "body_quat_w": quat[:, bperm].astype(np.float32),
        "body_lin_vel_w": np.zeros((n, len(names), 3), np.float32),
        "body_ang_vel_w": np.zeros((n, len(names), 3), np.float32),
    }


# ------------------------------------------------------------------------------ qpos-layout npz

def test_qpos_npz_reproduces_csv_bodies(hands_up, tmp_path):
    """The same clip as a qpos-layout npz (float32, joints and bodies shuffled, extra bodies) gives the
    CSV's body poses. Tolerance 1e-5 m / rad: the qpos is rounded to float32 (6e-8 relative; measured
    1.2e-7 m over the ~1 m chains); a wrong joint or body match, or a quaternion order, is off by cm."""
    csv, traj, ref = hands_up
    path = tmp_path / "hands_up_qpos.npz"
    np.savez(path, **_qpos_payload(traj, ref, np.random.default_rng(0)))
    m = readers.load_motion(path)
    assert m.fps == 60.0 and m.num_frames == ref.num_frames == 442
    assert m.metadata["source_format"] == "qpos_npz"
    assert m.metadata["fk_bodies_checked"] == len(g1.BODY_NAMES)
    assert sorted(m.metadata["file_bodies_ignored"]) == ["head_link", "world"]
    assert readers.body_offset_warning(m.metadata) is None  # pmx's own model: no offset to report
    err = np.abs(m.body_pos_w - ref.body_pos_w).max()
    print(f"qpos npz vs CSV: max body position error {err:.2e} m")
    assert err < 1e-5
    assert rotations.quat_error_angle(m.body_quat_w.astype(np.float64), ref.body_quat_w.astype(np.float64)).max() < 1e-5
    np.testing.assert_allclose(m.joint_pos, ref.joint_pos, atol=1e-6)
    # resampled to the control rate, the same as the CSV resampled
    m50 = readers.load_motion(path, target_fps=CONTROL_FPS)
    ref50 = readers.load_motion(csv, fps=60.0, target_fps=CONTROL_FPS)
    assert m50.num_frames == ref50.num_frames == 368
    assert np.abs(m50.body_pos_w - ref50.body_pos_w).max() < 1e-5
    np.testing.assert_array_equal(m50.foot_contact, ref50.foot_contact)


def _tamper_xyzw(p):
    q = p["joint_pos"]
    q[:, 3:7] = q[:, [4, 5, 6, 3]]


def _tamper_nan(p):
    p["joint_pos"][7, 12] = np.nan


def _tamper_columns(p):
    p["joint_pos"] = p["joint_pos"][:, :35]


def _tamper_qvel(p):
    p["joint_vel"] = p["joint_vel"][:, :29]


def _tamper_no_fps(p):
    del p["fps"]


def _tamper_no_body_names(p):
    del p["body_names"]


def _tamper_joint_names(p):
    p["joint_names"] = np.asarray(list(p["joint_names"][:-1]) + ["tail_joint"])


def _tamper_quat_norm(p):
    p["joint_pos"][3, 3:7] *= 1.5


@pytest.mark.parametrize("tamper, expected", [
    (_tamper_xyzw, "x y z w"),
    (_tamper_nan, "joint_pos has a non-finite value (NaN or inf) at index (7, 12) (frame 7)"),
    (_tamper_columns, "joint_pos has shape (20, 35): expected (T, 29) joint angles"),
    (_tamper_qvel, "joint_vel has shape (20, 29), expected (20, 35)"),
    (_tamper_no_fps, "fps missing (key 'fps' absent)"),
    (_tamper_no_body_names, "missing keys ['body_names']"),
    (_tamper_joint_names, "unknown joint names ['tail_joint']"),
    (_tamper_quat_norm, "(root quaternion) have norm 1.5 at frame 3"),
])
def test_qpos_npz_errors_name_file_and_problem(hands_up, tmp_path, tamper, expected):
    _, traj, ref = hands_up
    payload = _qpos_payload(traj, ref, np.random.default_rng(1), frames=20)
    tamper(payload)
    path = tmp_path / "bad.npz"
    np.savez(path, **payload)
    with pytest.raises(MotionFileError) as exc:
        readers.load_motion(path)
    assert str(exc.value).startswith(f"{path}: ") and expected in str(exc.value), str(exc.value)


def test_qpos_npz_fps_mismatch_and_bodies_optional(hands_up, tmp_path):
    _, traj, ref = hands_up
    payload = _qpos_payload(traj, ref, np.random.default_rng(2), frames=20)
    path = tmp_path / "q.npz"
    np.savez(path, **payload)
    with pytest.raises(MotionFileError, match="the file says fps 60, the caller says 50"):
        readers.load_motion(path, fps=50)
    for key in ("body_names", "body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w", "joint_vel"):
        del payload[key]
    np.savez(path, **payload)
    m = readers.load_motion(path)  # qpos alone: bodies by FK, nothing to cross-check
    assert "fk_bodies_checked" not in m.metadata
    assert np.abs(m.body_pos_w - ref.body_pos_w[:20]).max() < 2e-5


# ------------------------------------------------------------------------------ a peer's qpos npz

HOLOSOMA = "holosoma_sub3_largebox_003_mj_40-80.npz"  # tests/data/README.md: holosoma 0.0.3, frames 40-79
# pmx bodies that holosoma's G1 description places elsewhere: waist_roll_link 9 mm lower along the waist
# yaw axis, and with it everything above (torso, both arms)
HOLOSOMA_OFFSET_BODIES = ["waist_roll_link", "torso_link"] + [
    f"{side}_{link}_link" for side in ("left", "right")
    for link in ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow", "wrist_roll", "wrist_pitch", "wrist_yaw")]


@pytest.fixture(scope="module")
def holosoma():
    """The committed slice of holosoma's own qpos npz: its path and arrays."""
    from conftest import data_file
    path = data_file(HOLOSOMA)
    return path, dict(np.load(path))


def test_holosoma_file_loads_with_its_body_offsets_reported(holosoma):
    """A peer's own file: the qpos is the motion (joints, root taken as they are), the file's bodies
    agree in every rotation (float64 rounding, measured 9e-8 rad) and in the position of every body
    below the waist; above it they sit where holosoma's description puts them, reported per body."""
    path, data = holosoma
    m = readers.load_motion(path)
    assert m.fps == 50.0 and m.num_frames == 40 and m.metadata["source_format"] == "qpos_npz"
    assert list(data["joint_names"]) == list(g1.JOINT_NAMES)  # holosoma's column order is pmx's
    np.testing.assert_allclose(m.joint_pos, data["joint_pos"][:, 7:], atol=1e-6)
    np.testing.assert_allclose(m.body_pos_w[:, m.body_index(g1.ROOT_BODY)], data["joint_pos"][:, :3], atol=1e-6)
    meta = m.metadata
    assert meta["fk_bodies_checked"] == len(g1.BODY_NAMES)
    assert "world" in meta["file_bodies_ignored"] and len(meta["file_bodies_ignored"]) == 21
    assert meta["fk_body_rot_max_error_rad"] < 1e-6
    offsets = meta["fk_body_pos_offset_m"]
    assert sorted(offsets) == sorted(g1.BODY_NAMES)
    over = sorted(n for n, v in offsets.items() if v > readers.BODY_POS_TOL_M)
    assert over == sorted(HOLOSOMA_OFFSET_BODIES)
    assert max(v for n, v in offsets.items() if n not in over) < 1e-6
    assert offsets["waist_roll_link"] == pytest.approx(0.009, abs=1e-6)
    assert 0.0095 < offsets["torso_link"] == meta["fk_body_pos_max_error_m"] < 0.011
    # a link offset, not a motion: in pmx's waist_yaw_link frame the file's waist_roll_link is the
    # same 9 mm below pmx's on every frame
    names = list(data["body_names"])
    yaw = m.body_index("waist_yaw_link")
    local = rotations.quat_rotate_inv(m.body_quat_w[:, yaw].astype(np.float64),
                                      data["body_pos_w"][:, names.index("waist_roll_link")]
                                      - m.body_pos_w[:, m.body_index("waist_roll_link")])
    np.testing.assert_allclose(local, np.tile([0.0, 0.0, -0.009], (40, 1)), atol=1e-6)
    warning = readers.body_offset_warning(meta)
    assert warning.startswith(f"{path}: 16 of the file's 30 bodies are more than 1 mm from pmx's forward "
                              "kinematics of its qpos (up to 10."), warning
    assert warning.split("mm, ")[1].startswith("torso_link)")


def test_cli_convert_and_info_of_holosoma_file(holosoma, tmp_path):
    path, _ = holosoma
    out = tmp_path / "holosoma.npz"
    r = subprocess.run([sys.executable, "-m", "pmx.motion", "convert", str(path), "--out", str(out)],
                       capture_output=True, text=True, cwd=REPO, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(f"wrote {out}: 40 frames at 50 fps")
    assert r.stderr.startswith(f"warning: {path}: 16 of the file's 30 bodies"), r.stderr
    np.testing.assert_array_equal(load(out).joint_pos, readers.load_motion(path).joint_pos)
    # info of the converted file lists the source file's offsets (kept in its metadata)
    r = subprocess.run([sys.executable, "-m", "pmx.motion", "info", str(out)], capture_output=True, text=True,
                       cwd=REPO, timeout=120)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    head = lines.index("source bodies     30 of the file's bodies against pmx's FK of its qpos: 14 within 1 mm; "
                       "largest offset over frames:")
    listed = [line.split() for line in lines[head + 1:]]
    assert [n for n, _, _ in listed] == [n for n in g1.BODY_NAMES if n in HOLOSOMA_OFFSET_BODIES]
    assert dict((n, v) for n, v, _ in listed)["waist_roll_link"] == "9.000"


def _xyzw_root(p):
    p["joint_pos"][:, 3:7] = rotations.wxyz_to_xyzw(p["joint_pos"][:, 3:7])


def _xyzw_everywhere(p):
    _xyzw_root(p)
    p["body_quat_w"] = rotations.wxyz_to_xyzw(p["body_quat_w"])


def _xyzw_everywhere_no_body_quats(p):
    _xyzw_everywhere(p)
    del p["body_quat_w"]


def _swap_joint_names(p):
    names = list(p["joint_names"])
    i, j = names.index("left_elbow_joint"), names.index("right_elbow_joint")
    names[i], names[j] = names[j], names[i]
    p["joint_names"] = np.asarray(names)


def _shift_root(p):
    p["joint_pos"][:, 0] += 0.002


@pytest.mark.parametrize("tamper, expected", [
    (_xyzw_root, "quaternion order: joint_pos columns 3:7 hold the root quaternion x y z w"),
    (_xyzw_everywhere, "quaternion order: the file's quaternions (joint_pos columns 3:7, body_quat_w) are x y z w"),
    (_xyzw_everywhere_no_body_quats, "more than two descriptions of the G1 differ (limit 0.05 m)"),
    (_swap_joint_names, "joint angles: body 'left_wrist_roll_link' at frame 38 is rotated 0.1115 rad"),
    (_shift_root, "root position: the file's 'pelvis' body at frame 0 is 0.002 m from joint_pos columns 0:3"),
])
def test_holosoma_file_with_a_wrong_qpos_is_refused(holosoma, tmp_path, tamper, expected):
    """The real file made wrong the ways a writer gets a qpos wrong: each is still a named error (the
    body offsets of the description are not)."""
    _, data = holosoma
    payload = {k: v.copy() for k, v in data.items()}
    tamper(payload)
    path = tmp_path / "wrong.npz"
    np.savez(path, **payload)
    with pytest.raises(MotionFileError) as exc:
        readers.load_motion(path)
    assert str(exc.value).startswith(f"{path}: ") and expected in str(exc.value), str(exc.value)


# ------------------------------------------------------------------------------ motion_files

def _touch(root: Path, *rels: str) -> None:
    for rel in rels:
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text("")


def test_motion_files_folders_globs_files(tmp_path):
    lib = tmp_path / "lib"
    _touch(lib, "dance/b.csv", "dance/a.npz", "karate/a.csv", "karate/deep/c.CSV", "notes.txt", "dance/.x.csv")
    got = motion_files([lib])
    assert [n for _, n in got] == ["dance/a", "dance/b", "karate/a", "karate/deep/c"]
    assert all(p.is_absolute() for p, _ in got)
    # a glob: names relative to the folder before its first wildcard
    assert [n for _, n in motion_files([str(lib / "*" / "a.*")])] == ["dance/a", "karate/a"]
    assert [n for _, n in motion_files([str(lib / "**" / "*.csv")])] == ["dance/b", "karate/a"]
    # single files by stem; colliding stems get their folder; duplicates (folder + file) once
    got = motion_files([lib / "karate/a.csv", lib / "dance/a.npz", lib / "dance/b.csv"])
    assert [n for _, n in got] == ["b", "dance/a", "karate/a"]
    got = motion_files([lib, lib / "dance/b.csv", str(lib / "dance" / "*.csv")])
    assert len(got) == 4 and [n for _, n in got].count("dance/b") == 1
    # the same stem with two extensions in one folder: the extension tells them apart
    _touch(lib, "dance/b.npz")
    assert [n for _, n in motion_files([lib / "dance/b.csv", lib / "dance/b.npz"])] == ["b.csv", "b.npz"]


@pytest.mark.parametrize("spec, problem", [
    ("lib/*.bvh", "the pattern matches no .csv or .npz motion file"),
    ("lib/missing.csv", "no such file or folder"),
    ("lib/empty", "folder holds no .csv or .npz motion file"),
    ("lib/notes.txt", "not a motion file"),
])
def test_motion_files_spec_matching_nothing_is_named(tmp_path, spec, problem):
    _touch(tmp_path / "lib", "a.csv", "notes.txt")
    (tmp_path / "lib" / "empty").mkdir()
    spec = str(tmp_path / spec)
    with pytest.raises(MotionFileError) as exc:
        motion_files([tmp_path / "lib" / "a.csv", spec])
    assert str(exc.value).startswith(f"{spec}: {problem}"), str(exc.value)


# ------------------------------------------------------------------------------ load_library

def _csv(path: Path, rows: np.ndarray) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, rows, delimiter=",", fmt="%.6f")
    return path


@pytest.fixture(scope="module")
def csv_rows(hands_up):
    csv = hands_up[0]
    return np.loadtxt(csv, delimiter=",")


def test_load_library_collects_every_bad_clip(tmp_path, csv_rows, hands_up):
    lib = tmp_path / "lib"
    _csv(lib / "good/a.csv", csv_rows[:30])
    (lib / "bad/columns.csv").parent.mkdir(parents=True)
    (lib / "bad/columns.csv").write_text("1.0,2.0\n")
    _csv(lib / "bad/one_frame.csv", csv_rows[:1])
    (lib / "bad/garbage.npz").write_bytes(b"not a zip")
    nan = csv_rows[:30].copy()
    nan[4, 9] = np.nan
    _csv(lib / "bad/nan.csv", nan)
    with pytest.raises(MotionLibraryError) as exc:
        load_library([lib], input_fps=60, progress=False)
    err = exc.value
    files = sorted(Path(f).name for f, _ in err.errors)
    assert files == ["columns.csv", "garbage.npz", "nan.csv", "one_frame.csv"]
    msg = str(err)
    assert msg.startswith(f"motion library {lib}: 4 of 5 clips cannot be used:")
    problems = dict((Path(f).name, p) for f, p in err.errors)
    assert "line 1: 2 columns" in problems["columns.csv"]
    assert "not an .npz archive" in problems["garbage.npz"]
    assert "line 5, column 10: non-finite" in problems["nan.csv"]
    assert "1 frame(s), at least 2" in problems["one_frame.csv"]
    for f, p in err.errors:
        assert f"  {f}: {p}" in msg
    # the CLI prints the same list and exits with status 2
    assert motion_cli.main(["convert", str(lib), "--out", str(tmp_path / "out"), "--input-fps", "60"]) == 2
    assert (tmp_path / "out/good/a.npz").is_file()


def test_load_library_clips_names_record_index(tmp_path, csv_rows, hands_up):
    lib = tmp_path / "lib"
    _csv(lib / "dance/long.csv", csv_rows[:90])
    _csv(lib / "karate/short.csv", csv_rows[100:130])
    # a pmx npz at 60 fps in the same library: resampled to the control rate like the CSVs
    readers.load_motion(lib / "dance/long.csv", fps=60.0).save(lib / "npz/long60.npz")
    a = load_library([lib], input_fps=60, progress=False)
    assert a.names == ("dance/long", "karate/short", "npz/long60")
    assert a.num_clips == 3 and a.fps == CONTROL_FPS
    assert list(a.frame_counts) == [75, 25, 75]  # 89 / 60 s -> 74 intervals at 50 Hz, +1
    np.testing.assert_allclose(a.durations, [74 * CTRL_DT, 24 * CTRL_DT, 74 * CTRL_DT])
    assert a.max_frames == 75
    assert a.sources[1] == str((lib / "karate/short.csv").resolve())
    rec = a.record()
    assert [c["name"] for c in rec["clips"]] == list(a.names)
    assert [c["frames"] for c in rec["clips"]] == [75, 25, 75]
    assert all(len(c["sha256"]) == 64 for c in rec["clips"])
    assert a.index("karate/short") == 1 and a.index(a.hashes[1]) == 1
    with pytest.raises(KeyError, match="library of 3 clips"):
        a.index("nope")
    # hashes: the same clips loaded again hash the same; different clips differ. The npz of the CSV at
    # 60 fps round-trips through float32 and is resampled from those values: about a quarter of its
    # values differ from the CSV clip's in their last float32 bit, so its exact-bytes hash is its own;
    # whether its grid hash is the CSV's depends on whether one of those values crosses a grid boundary
    # (a chance of about 1e-3 each), so it is not asserted
    b = load_library([lib], input_fps=60, progress=False)
    assert a.hashes == b.hashes
    assert a.hashes[0] != a.hashes[1] != a.hashes[2]
    assert float32_clip_sha256(a.motions[0]) != float32_clip_sha256(a.motions[2])
    assert clip_sha256(a.motions[0]) == a.hashes[0]
    m = a.motions[0]
    assert clip_sha256(m.replace(joint_pos=m.joint_pos + np.float32(1e-3))) != a.hashes[0]
    assert clip_sha256(m.replace(fps=60.0)) != a.hashes[0]


def test_single_library_and_invalid_libraries(hands_up):
    m = hands_up[2]
    one = MotionLibrary.single(m, "hands_up", "x.csv")
    assert one.num_clips == 1 and one.names == ("hands_up",) and one.hashes == (clip_sha256(m),)
    assert one.max_frames == m.num_frames and one.fps == 60.0
    with pytest.raises(ValueError, match="duplicate clip names"):
        MotionLibrary(("a", "a"), (m, m), ("", ""), ("h", "h"))
    with pytest.raises(ValueError, match="different frame rates"):
        MotionLibrary(("a", "b"), (m, readers.load_motion(hands_up[0], fps=60.0, target_fps=50)), ("", ""), ("h", "i"))


def test_env_check_is_the_motion_check(hands_up):
    """The environment's check (pmx.sim) is the motion package's one check: same error, same file."""
    from pmx.sim.reference_state import check_motion
    m = hands_up[2]  # 60 fps
    with pytest.raises(MotionFileError) as exc:
        check_motion(m, CTRL_DT)
    assert str(exc.value).startswith(f"{hands_up[0]}: motion is at 60 fps but the control rate is 50 Hz")


def test_motion_imports_no_sim_or_human_data():
    code = ("import sys, pmx.motion, pmx.motion.library, pmx.motion.__main__; "
            "bad = sorted(m for m in sys.modules if m.startswith(('pmx.sim', 'pmx.data', 'pmx.rl', 'pmx.eval'))); "
            "print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


# ------------------------------------------------------------------------------ convert CLI

def test_cli_convert_library(tmp_path, csv_rows):
    src = tmp_path / "src"
    _csv(src / "dance/one.csv", csv_rows[:61])
    _csv(src / "karate/two.csv", csv_rows[200:231])
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "pmx.motion", "convert", str(src), "--out", str(out),
                        "--input-fps", "60"], capture_output=True, text=True, cwd=REPO, timeout=120,
                       env={**__import__("os").environ, "PMX_PROGRESS": "1"})
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 3
    assert lines[0].split()[:5] == ["dance/one", "51", "frames", "1.00", "s"]
    assert lines[1].split()[:5] == ["karate/two", "26", "frames", "0.50", "s"]
    assert "contact left" in lines[0] and lines[0].endswith(str(out / "dance/one.npz"))
    assert lines[2] == f"converted 2 of 2 clips: 77 frames, 1.5 s (0.0 min) at 50 fps -> {out}"
    assert "convert [" in r.stderr and "2/2 100.0%" in r.stderr  # the progress bar
    a = load(out / "dance/one.npz")
    assert a.fps == 50.0 and a.num_frames == 51
    ref = readers.load_motion(src / "dance/one.csv", fps=60.0, target_fps=50.0)
    np.testing.assert_array_equal(a.body_pos_w, ref.body_pos_w)
    # the converted folder is itself a library
    lib = load_library([out], progress=False)
    assert lib.names == ("dance/one", "karate/two") and list(lib.frame_counts) == [51, 26]
