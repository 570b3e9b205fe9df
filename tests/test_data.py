"""pmx.data readers and labels: resampling, the paper's contact rule, mat foot sums and o_ref,
MotionPRO write/read and its error cases, AMASS / SMPL-X keys, BVH parsing and FK, the CMU clip."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from pmx import pressure as pressure_mod
from pmx import rotations as R
from pmx.body import feet, kinematics
from pmx.body.model import BodyModel
from pmx.body.smpl_tree import CONTACT_JOINTS, JOINT_INDEX, SMPL_TO_ZUP
from pmx.data import amass, bvh, contacts, mat as matmod, motionpro
from pmx.data.human import HumanMotion, MatGeometry
from pmx.data.load import load_human, save_human
from pmx.progress import progress
from pmx.data.resample import resample_human

UPRIGHT = R.mat_to_axis_angle(SMPL_TO_ZUP)


def standing(T, body=None, xy=(0.0, 0.0)):
    """Upright rest pose standing on z = 0 at ``xy``, T frames, as SMPL params + posed arrays."""
    body = body or BodyModel.builtin(1.70)
    go = np.tile(UPRIGHT, (T, 1))
    bp = np.zeros((T, 23, 3))
    p0 = body.forward(go[:1], bp[:1], np.zeros((1, 3)))
    floor = feet.sole_points(p0.joints, p0.rotations, 1.70)[..., 2].min()
    tr = np.tile([xy[0] - p0.joints[0, 0, 0], xy[1] - p0.joints[0, 0, 1], -floor], (T, 1))
    p = body.forward(go, bp, tr)
    return go, bp, tr, p


def motion_from(go, bp, tr, fps, body=None, **kw):
    body = body or BodyModel.builtin(1.70)
    p = body.forward(go, bp, tr)
    return HumanMotion(fps=fps, global_orient=go, body_pose=bp, transl=tr, joints=p.joints,
                       joint_rot=p.rotations, source="test", **kw).validate()


# -- resampling ---------------------------------------------------------------------------------
def test_constant_rate_rotation_stays_constant_rate_after_resampling():
    fps, T, w = 30.0, 31, 2.5                           # rad/s about world z, and a knee at 1.5 rad/s
    t = np.arange(T) / fps
    yaw = R.axis_angle_to_mat(np.stack([0 * t, 0 * t, w * t], -1))
    go = R.mat_to_axis_angle(yaw @ SMPL_TO_ZUP)
    bp = np.zeros((T, 23, 3))
    bp[:, 3, 0] = 1.5 * t                               # left_knee (joint 4) flexion
    contact = np.zeros((T, 24), bool)
    contact[: T // 2, 7] = True
    m = motion_from(go, bp, np.zeros((T, 3)), fps, contact=contact)
    r = resample_human(m, 50.0)
    assert r.fps == 50.0 and r.num_frames == 51        # 1 s at 50 Hz, last frame within the clip
    q = R.mat_to_quat(r.joint_rot[:, 0])
    ang = R.quat_error_angle(q[:-1], q[1:])
    np.testing.assert_allclose(ang, w / 50.0, atol=1e-9)
    # small steps (dot > 0.9995) take quat_slerp's normalised-lerp branch: error O(step^3), here < 1e-6
    np.testing.assert_allclose(np.linalg.norm(r.body_pose[:, 3], axis=-1), 1.5 * np.arange(51) / 50, atol=2e-6)
    # joints recomputed with the motion's own skeleton
    fk = BodyModel.builtin(1.70).forward(r.global_orient, r.body_pose, r.transl)
    np.testing.assert_allclose(r.joints, fk.joints, atol=1e-9)
    assert r.contact.dtype == bool and r.contact[:24, 7].all() and not r.contact[27:, 7].any()


# -- contact rule ----------------------------------------------------------------------------------
def test_contact_rule_on_a_hand_made_mat():
    mat = MatGeometry(rows=40, cols=30, cell_m=0.05, origin_x=0.0, origin_y=0.0)
    T = 4
    joints = np.full((T, 24, 3), 0.5)                   # everything 0.5 m up, over cell (10, 10)
    la = JOINT_INDEX["left_ankle"]
    joints[:, la] = [0.525, 0.525, 0.05]                # over cell (10, 10), low
    joints[1, la, 2] = 0.2                              # too high (> tau2)
    joints[3, la, :2] = [-1.0, -1.0]                    # off the mat
    joints[:, 0] = [0.525, 0.525, 0.05]                 # pelvis: low and loaded, but not a contact joint
    p = np.zeros((T, 40, 30))
    p[:, 7:13, 7:13] = 0.1 / 36 * 1.5                   # 6x6 block rows/cols 7..12 around (10, 10): 0.15 > 0.1
    p[2, 7:13, 7:13] = 0.09 / 36                        # frame 2: only 0.09 <= tau1
    c = contacts.contact_labels(joints, p, mat)
    assert c.shape == (T, 24)
    assert c[:, la].tolist() == [True, False, False, False]
    assert not c[:, 0].any()
    # the window is rows r-3 .. r+2: a load just outside it does not count
    q = np.zeros((1, 40, 30))
    q[0, 13, 10] = 1.0
    assert not contacts.contact_labels(joints[:1], q, mat)[0, la]
    q[0, 12, 10] = 1.0
    assert contacts.contact_labels(joints[:1], q, mat)[0, la]
    with pytest.raises(ValueError, match="mat geometry says 40x30"):
        contacts.contact_labels(joints, np.zeros((T, 30, 40)), mat, where="seq-x")


def test_contact_rule_boundaries_follow_the_paper():
    """P_j >= tau1 and D_j <= tau2 (the paper's equation); strict=True is the release code's P_j > tau1."""
    mat = MatGeometry(rows=40, cols=30, cell_m=0.05, origin_x=0.0, origin_y=0.0)
    la = JOINT_INDEX["left_ankle"]
    joints = np.full((3, 24, 3), 0.5)
    joints[:, la] = [0.525, 0.525, contacts.TAU2_M]     # exactly tau2 high: passes the height test
    joints[2, la, 2] = np.nextafter(contacts.TAU2_M, 1.0)
    p = np.zeros((3, 40, 30))
    p[:, 10, 10] = contacts.TAU1                        # a window sum of exactly tau1 (one cell, exact)
    p[1, 10, 10] = np.nextafter(contacts.TAU1, 0.0)
    assert contacts.contact_labels(joints, p, mat)[:, la].tolist() == [True, False, False]
    assert contacts.contact_labels(joints, p, mat, strict=True)[:, la].tolist() == [False, False, False]
    # tau1 = 0 must not label a joint off the mat (no pressure there at all) as touching
    off = joints.copy()
    off[:, la, :2] = -1.0
    assert not contacts.contact_labels(off, p, mat, tau1=0.0)[:, la].any()


# -- mat foot sums and o_ref --------------------------------------------------------------------------
def test_foot_sums_and_offset_on_a_synthetic_mat():
    mat = MatGeometry()
    go, bp, tr, p = standing(3)
    J, Rw = p.joints, p.rotations
    regions = matmod.foot_regions(J, mat, Rw, 1.70)
    sp = feet.sole_points(J, Rw, 1.70)
    cells, inside = matmod.cell_index(sp[0], mat)
    assert inside.all()
    for k in range(2):                                  # every sole point lies in its own foot's region
        assert regions[0, k][cells[k, :, 0], cells[k, :, 1]].all()
        assert not regions[0, 1 - k][cells[k, :, 0], cells[k, :, 1]].any()
    pr = np.zeros((3, mat.rows, mat.cols))
    pr[0][regions[0, 0]] = 0.5
    pr[0][regions[0, 1]] = 0.25
    pr[0, 0:5, 0:5] = 1.0                               # a hand far from the feet: not counted
    pr[1][regions[1, 1]] = 0.8                          # right foot only; frame 2 empty (flight)
    sums = matmod.foot_pressure_sums(pr, J, mat, Rw, 1.70)
    nl, nr = regions[0, 0].sum(), regions[0, 1].sum()
    np.testing.assert_allclose(sums[0], [0.5 * nl, 0.25 * nr])
    np.testing.assert_allclose(sums[1], [0.0, 0.8 * nr])
    np.testing.assert_allclose(sums[2], [0.0, 0.0])
    o = matmod.human_pressure_offset(pr, J, mat, Rw, 1.70)
    np.testing.assert_allclose(o[:2], pressure_mod.pressure_offset(sums[:2, 0], sums[:2, 1]))
    assert o[2] == pytest.approx(pressure_mod.K_AIRBORNE)
    assert 0 < o[0] < 1 and o[1] == pytest.approx(1.0, abs=1e-6)


# -- MotionPRO ---------------------------------------------------------------------------------------
SMALL_MAT = MatGeometry(rows=40, cols=32, cell_m=0.05, origin_x=-1.0, origin_y=-0.8)


def small_sequence(T=8, folder="unused"):
    rng = np.random.default_rng(0)
    go, bp, tr, p = standing(T)
    regions = matmod.foot_regions(p.joints, SMALL_MAT, p.rotations, 1.70)
    pr = np.where(regions.any(1), 0.6, 0.0) + 0.0
    smpl = {"betas": np.zeros(10), "body_pose": bp.reshape(T, 69), "global_orient": go, "transl": tr}
    return motionpro.MotionProSequence(
        folder=folder, pressure=pr, smpl=smpl, fps=30.0,
        bbox=np.c_[np.arange(T), np.sort(rng.uniform(size=(T, 2, 2)) * 100, axis=1).reshape(T, 4), np.ones(T)],
        features=rng.normal(size=(T, 16)).astype(np.float32), keypoints=p.joints,
        contact=None, mat=SMALL_MAT, metadata={"world_from_smpl": np.eye(3).tolist()})


def write_small(root, T=8):
    seq = small_sequence(T)
    folder = root / "20240101" / "s01" / "walk"
    motionpro.write_sequence(folder, seq, source="test")
    (folder / "color").mkdir()
    for i in range(T):
        (folder / "color" / f"{i:06d}.png").write_bytes(b"")
    return folder, seq


def test_motionpro_write_read_round_trip_and_listing(tmp_path):
    folder, seq = write_small(tmp_path)
    assert motionpro.list_sequences(tmp_path) == [folder]
    back = motionpro.read_sequence(folder)
    assert back.mat == SMALL_MAT and back.fps == 30.0 and len(back.rgb_paths) == 8
    np.testing.assert_allclose(back.pressure, seq.pressure, atol=0.5 / 255)
    for k in motionpro.SMPL_KEYS:
        np.testing.assert_allclose(back.smpl[k], seq.smpl[k], atol=1e-6)
    np.testing.assert_allclose(back.features, seq.features)
    m = motionpro.sequence_to_human(back)
    assert m.contact_source == "mat" and m.pressure.shape == (8, 40, 32)
    np.testing.assert_allclose(m.joints, seq.keypoints, atol=1e-5)
    assert m.contact[:, [7, 8]].all() and not m.contact[:, [20, 21]].any()
    np.testing.assert_allclose(m.pressure_offset, 0.5, atol=0.1)           # symmetric stance
    loaded = load_human(folder)
    assert loaded.contact_source == "mat" and loaded.num_frames == 8


def _resave_npy(path, fn):
    a = np.load(path, allow_pickle=True)
    np.save(path, fn(a), allow_pickle=True)


def test_motionpro_errors_name_the_file(tmp_path):
    folder, _ = write_small(tmp_path / "a")
    _resave_npy(folder / "bbox.npy", lambda a: a[:-1])
    with pytest.raises(motionpro.MotionProError, match=r"walk.*different lengths.*bbox\.npy: 7"):
        motionpro.read_sequence(folder)

    folder, _ = write_small(tmp_path / "b")
    with pytest.raises(motionpro.MotionProError, match=r"pressure\.npz.*40x32.*160x120"):
        motionpro.read_sequence(_drop_meta(folder))

    folder, _ = write_small(tmp_path / "c")
    _resave_npy(folder / "smpl.npy", lambda a: {k: v for k, v in a.item().items() if k != "transl"})
    with pytest.raises(motionpro.MotionProError, match=r"smpl\.npy: missing SMPL keys \['transl'\]"):
        motionpro.read_sequence(folder)

    folder, _ = write_small(tmp_path / "d")
    def nan_transl(a):
        d = a.item()
        d["transl"][3, 1] = np.nan
        return d
    _resave_npy(folder / "smpl.npy", nan_transl)
    with pytest.raises(motionpro.MotionProError, match=r"smpl\.npy: transl contains NaN.*\[3\]"):
        motionpro.read_sequence(folder)


    folder, _ = write_small(tmp_path / "e")
    _resave_npy(folder / "bbox.npy", lambda a: a[:, [0, 3, 4, 1, 2, 5]])   # corners swapped
    with pytest.raises(motionpro.MotionProError, match=r"bbox\.npy: boxes with x2 < x1"):
        motionpro.read_sequence(folder)

    folder, _ = write_small(tmp_path / "f")
    _resave_npy(folder / "bbox.npy", lambda a: a[::-1])
    with pytest.raises(motionpro.MotionProError, match=r"bbox\.npy: column 0 must be increasing integer"):
        motionpro.read_sequence(folder)

    folder, seq = write_small(tmp_path / "g")
    np.savez(folder / "pressure.npz", pressure=seq.pressure)           # fractions, not 8-bit counts
    with pytest.raises(motionpro.MotionProError, match=r"pressure\.npz: pressure holds fractions.*255"):
        motionpro.read_sequence(folder)

    folder, _ = write_small(tmp_path / "h")
    np.save(folder / "contact.npy", np.full((8, 10), 0.7))
    with pytest.raises(motionpro.MotionProError, match=r"contact\.npy: per-joint labels must be 0/1"):
        motionpro.read_sequence(folder)


def test_mat_presets_and_the_cropped_release(tmp_path):
    assert MatGeometry.preset("motionpro") == MatGeometry()
    assert MatGeometry.centred(160, 120, 0.0125) == MatGeometry()
    crop = MatGeometry.preset("motionpro_cropped")
    assert (crop.rows, crop.cols, crop.cell_m) == (37, 110, 0.01315)
    np.testing.assert_allclose(crop.size_m, (0.48655, 1.4465))
    np.testing.assert_allclose(matmod.cell_to_world([[18, 54.5]], crop), [[0.0, 0.0]], atol=1e-12)  # centred
    assert MatGeometry.matching((5, 37, 110)) == "motionpro_cropped" and MatGeometry.matching((4, 5)) is None
    with pytest.raises(ValueError, match="unknown mat preset 'x'"):
        MatGeometry.preset("x")
    # A 37 x 110 release folder (no meta.json): the default geometry refuses it and names the preset
    T = 4
    go, bp, tr, p = standing(T)
    counts = np.zeros((T, 37, 110))
    counts[:, 15:20, 40:50] = 200
    folder = tmp_path / "crop" / "s1" / "m1"
    motionpro.write_sequence(folder, motionpro.MotionProSequence(
        folder=folder, pressure=counts / 255.0, mat=crop,
        smpl={"betas": np.zeros(10), "body_pose": bp.reshape(T, 69), "global_orient": go, "transl": tr}))
    (folder / "meta.json").unlink()
    with pytest.raises(motionpro.MotionProError, match=r"37x110.*mat='motionpro_cropped'"):
        motionpro.read_sequence(folder)
    seq = motionpro.read_sequence(folder, mat="motionpro_cropped")
    assert seq.mat == crop
    np.testing.assert_allclose(seq.pressure[:, 15:20, 40:50], 200 / 255)   # counts / 255
    m = load_human(folder, mat="motionpro_cropped")
    assert m.mat == crop and m.pressure.shape == (T, 37, 110)


def _drop_meta(folder):
    (folder / "meta.json").unlink()  # without meta.json the default 160x120 geometry applies
    return folder


# -- AMASS ---------------------------------------------------------------------------------------------
def test_amass_smplh_and_smplx_spellings(tmp_path):
    rng = np.random.default_rng(7)
    T = 24
    root = rng.normal(scale=0.3, size=(T, 3))
    body21 = rng.normal(scale=0.3, size=(T, 63))
    trans = rng.normal(size=(T, 3))
    h = tmp_path / "smplh.npz"
    np.savez(h, poses=np.c_[root, body21, rng.normal(size=(T, 90))], trans=trans, betas=np.zeros(16),
             mocap_framerate=np.array(120.0), gender=np.array("female"))
    x = tmp_path / "smplx.npz"
    np.savez(x, root_orient=root, pose_body=body21, pose_hand=rng.normal(size=(T, 90)), trans=trans,
             betas=np.zeros(16), mocap_frame_rate=np.array(120.0))
    x165 = tmp_path / "smplx165.npz"
    np.savez(x165, poses=np.c_[root, body21, rng.normal(size=(T, 99))], trans=trans,
             mocap_frame_rate=np.array(120.0))
    ms = [amass.read_amass(p) for p in (h, x, x165)]
    for m in ms:
        assert m.fps == 120.0 and m.body_pose.shape == (T, 23, 3)
        np.testing.assert_allclose(m.body_pose[:, :21].reshape(T, 63), body21)
        assert not m.body_pose[:, 21:].any()                  # SMPL hand joints 22, 23: zero
        np.testing.assert_allclose(m.joints, ms[0].joints)
    assert ms[0].metadata["layout"] == "smplh" and ms[1].metadata["frame_rate_key"] == "mocap_frame_rate"
    r = amass.read_amass(h, fps=30.0)
    assert r.fps == 30.0 and r.num_frames == 6
    np.testing.assert_allclose(r.transl, trans[::4], atol=1e-12)
    bad = tmp_path / "bad.npz"
    np.savez(bad, poses=np.zeros((T, 156)), trans=trans)
    with pytest.raises(amass.AmassError, match=r"bad\.npz: no frame rate"):
        amass.read_amass(bad)
    np.savez(bad, poses=np.zeros((T, 156)), trans=trans[:-1], mocap_framerate=np.array(120.0))
    with pytest.raises(amass.AmassError, match=r"bad\.npz: trans has shape \(23, 3\), poses have 24 frames"):
        amass.read_amass(bad)
    nan_poses = np.zeros((T, 156))
    nan_poses[5, 10] = np.nan
    np.savez(bad, poses=nan_poses, trans=trans, mocap_framerate=np.array(120.0))
    with pytest.raises(amass.AmassError, match=r"bad\.npz: poses contains NaN"):
        amass.read_amass(bad)
    m = load_human(h, fps=30.0)
    assert m.contact_source == "geometry" and m.pressure_offset.shape == (6,)


# -- BVH -----------------------------------------------------------------------------------------------
TINY_BVH = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Chest
  {
    OFFSET 0 2 0
    CHANNELS 3 Yrotation Xrotation Zrotation
    End Site
    {
      OFFSET 1 0 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.01
1 2 3 90 0 0 0 90 0
1 2 3 90 90 0 0 0 0
"""


def test_bvh_parser_and_fk_on_a_hand_written_file():
    clip = bvh.parse_bvh(TINY_BVH, "tiny.bvh")
    assert clip.names == ("Hips", "Chest", "Chest_End") and clip.parents == (-1, 0, 1)
    assert clip.fps == pytest.approx(100.0) and clip.num_frames == 2
    pos, rot = bvh.bvh_fk(clip)
    # frame 0: root Rz(90) at (1,2,3); chest at root + Rz90 (0,2,0) = (-1,2,3); chest Rx(90) keeps x
    np.testing.assert_allclose(pos[0], [[1, 2, 3], [-1, 2, 3], [-1, 3, 3]], atol=1e-12)
    # frame 1: root Rz(90) @ Rx(90) (channel order Z then X): Rx90 (0,2,0) = (0,0,2), Rz90 keeps z
    np.testing.assert_allclose(pos[1, 1], [1, 2, 5], atol=1e-12)
    np.testing.assert_allclose(rot[1, 0], R.euler_to_mat(np.deg2rad([90.0, 90.0, 0.0]), "ZXY"), atol=1e-12)
    with pytest.raises(bvh.BvhError, match=r"tiny\.bvh: MOTION has 17 values, expected 2 frames x 9"):
        bvh.parse_bvh(TINY_BVH.rsplit(" ", 1)[0] + "\n", "tiny.bvh")


LAFAN1_TREE = [  # (name, SMPL joint it stands for, parent name)
    ("Hips", "pelvis", None), ("LeftUpLeg", "left_hip", "Hips"), ("LeftLeg", "left_knee", "LeftUpLeg"),
    ("LeftFoot", "left_ankle", "LeftLeg"), ("LeftToe", "left_foot", "LeftFoot"),
    ("RightUpLeg", "right_hip", "Hips"), ("RightLeg", "right_knee", "RightUpLeg"),
    ("RightFoot", "right_ankle", "RightLeg"), ("RightToe", "right_foot", "RightFoot"),
    ("Spine", "spine1", "Hips"), ("Spine1", "spine2", "Spine"), ("Spine2", "spine3", "Spine1"),
    ("Neck", "neck", "Spine2"), ("Head", "head", "Neck"),
    ("LeftShoulder", "left_collar", "Spine2"), ("LeftArm", "left_shoulder", "LeftShoulder"),
    ("LeftForeArm", "left_elbow", "LeftArm"), ("LeftHand", "left_wrist", "LeftForeArm"),
    ("RightShoulder", "right_collar", "Spine2"), ("RightArm", "right_shoulder", "RightShoulder"),
    ("RightForeArm", "right_elbow", "RightArm"), ("RightHand", "right_wrist", "RightForeArm"),
]


def lafan1_bvh(angles_deg, root_cm, frame_time):
    """A LAFAN1-named BVH (cm, y up, z forward) whose skeleton is the built-in one at 1.70 m."""
    from pmx.body import skeleton
    rest = skeleton.rest_joints(1.70) * 100.0
    names = [n for n, _, _ in LAFAN1_TREE]
    kids = {n: [c for c, _, p in LAFAN1_TREE if p == n] for n in names}
    smpl = {n: JOINT_INDEX[j] for n, j, _ in LAFAN1_TREE}
    par = {n: p for n, _, p in LAFAN1_TREE}
    lines = ["HIERARCHY"]

    def emit(n, depth):
        pad = "  " * depth
        off = rest[smpl[n]] - (rest[smpl[par[n]]] if par[n] else 0.0)
        lines.append(f"{pad}{'ROOT' if par[n] is None else 'JOINT'} {n}")
        lines.append(pad + "{")
        lines.append(f"{pad}  OFFSET {off[0]:.9f} {off[1]:.9f} {off[2]:.9f}")
        ch = "6 Xposition Yposition Zposition" if par[n] is None else "3"
        lines.append(f"{pad}  CHANNELS {ch} Zrotation Xrotation Yrotation")
        for c in kids[n]:
            emit(c, depth + 1)
        if n in ("LeftHand", "RightHand"):                    # SMPL's hand joint: the end site
            h = rest[JOINT_INDEX["left_hand" if n[0] == "L" else "right_hand"]] - rest[smpl[n]]
            lines.extend([pad + "  End Site", pad + "  {", f"{pad}    OFFSET {h[0]:.9f} {h[1]:.9f} {h[2]:.9f}", pad + "  }"])
        lines.append(pad + "}")

    emit("Hips", 0)
    T = angles_deg.shape[0]
    lines += ["MOTION", f"Frames: {T}", f"Frame Time: {frame_time}"]
    for t in range(T):
        vals = list(root_cm[t])
        order = []
        def walk(n):
            order.append(n)
            for c in kids[n]:
                walk(c)
        walk("Hips")
        for n in order:
            vals += list(angles_deg[t, names.index(n)])
        lines.append(" ".join(f"{v:.9f}" for v in vals))
    return "\n".join(lines) + "\n", names


def test_lafan1_skeleton_maps_exactly_onto_smpl_and_resamples():
    rng = np.random.default_rng(11)
    T = 9
    ang = rng.uniform(-25, 25, size=(T, len(LAFAN1_TREE), 3))
    root = np.c_[np.linspace(0, 30, T), np.full(T, 95.0), np.zeros(T)]
    text, names = lafan1_bvh(ang, root, 1 / 60)
    clip = bvh.parse_bvh(text, "lafan1_like.bvh")
    for rest in ("builtin", "bvh"):
        m = bvh.bvh_to_human(clip, rest=rest)
        md = m.metadata
        assert md["skeleton"] == "lafan1" and md["units"] == "cm" and m.height == pytest.approx(1.70, abs=1e-6)
        assert md["fk_residual_max_m"] < 1e-6                  # the same skeleton: FK is exact
    # local rotations are the BVH's own up to the change of basis of the rest frame (pelvis -> spine3
    # taken as up), which conjugates them and so keeps every joint's rotation angle
    for bname in ("LeftLeg", "RightForeArm", "Neck"):
        k = names.index(bname)
        qb = R.mat_to_quat(R.euler_to_mat(np.deg2rad(ang[:, k]), "ZXY"))
        q = R.axis_angle_to_quat(m.body_pose[:, JOINT_INDEX[LAFAN1_TREE[k][1]] - 1])
        np.testing.assert_allclose(R.quat_angle(q), R.quat_angle(qb), atol=1e-6)
    m = bvh.bvh_to_human(clip)
    r = bvh.bvh_to_human(clip, fps=30.0)                     # 60 -> 30 Hz: grid points coincide
    assert r.fps == 30.0 and r.num_frames == 5
    np.testing.assert_allclose(R.axis_angle_to_mat(r.body_pose), R.axis_angle_to_mat(m.body_pose[::2]), atol=1e-6)
    np.testing.assert_allclose(r.joints, m.joints[::2], atol=1e-6)


def test_cmu_clip_loads_with_plausible_body_and_feet_on_the_floor():
    from conftest import data_file

    path = data_file("01_01.bvh.gz")
    clip = bvh.read_bvh(path)
    assert clip.num_frames == 2752 and clip.fps == pytest.approx(120.0, rel=1e-4)
    m = bvh.bvh_to_human(clip)
    md = m.metadata
    assert md["skeleton"] == "cmu" and md["units"] == "cmu"
    assert 1.5 <= m.height <= 1.9
    low = feet.sole_heights(m.joints, m.joint_rot, m.height).min(-1)     # lowest sole point per frame
    assert abs(np.percentile(low, 5)) < 1e-6 and np.median(low) < 0.05
    # bones aim from the posed joint, so an offset upstream is not carried down the chain
    assert md["fk_residual_mean_m"] < 0.045                     # measured 3.7 cm (was 6.4 cm)
    res = {}
    for rest in ("scaled", "bvh"):
        own = bvh.bvh_to_human(clip, rest=rest)
        res[rest] = own.metadata["fk_residual_per_joint_m"]
        rest_j = np.asarray(own.metadata["rest_joints"])
        fk = kinematics.forward_kinematics(own.global_orient, own.body_pose, own.transl, rest_j)
        np.testing.assert_allclose(fk.joints, own.joints, atol=1e-9)
        assert own.metadata["fk_residual_mean_m"] < {"scaled": 0.02, "bvh": 0.01}[rest]   # 1.3 / 0.5 cm
    # "scaled" keeps the built-in bone directions: its bones are the built-in ones, lengths the clip's
    unit = np.asarray(bvh.bvh_to_human(clip, rest="scaled").metadata["rest_joints"])
    b = unit[JOINT_INDEX["left_knee"]] - unit[JOINT_INDEX["left_hip"]]
    from pmx.body import skeleton
    ref = skeleton.rest_joints(1.7)
    rb = ref[JOINT_INDEX["left_knee"]] - ref[JOINT_INDEX["left_hip"]]
    np.testing.assert_allclose(b / np.linalg.norm(b), rb / np.linalg.norm(rb), atol=1e-12)
    for j in ("left_wrist", "right_wrist", "left_foot", "right_foot"):      # end effectors within 5 mm
        assert res["scaled"][j] < 0.005 and res["bvh"][j] < 0.005
    h = load_human(path, fps=30.0)
    assert h.fps == 30.0 and h.contact_source == "geometry"
    o = h.pressure_offset
    assert np.isclose(o, 2.0).sum() > 30 and ((o > 0.05) & (o < 0.95)).sum() > 100  # hops: flight + both feet


# -- the pmx npz and progress -----------------------------------------------------------------------
def test_save_and_load_human_round_trip(tmp_path):
    T = 5
    go, bp, tr, p = standing(T)
    m = motion_from(go, bp, tr, 30.0, contact=np.ones((T, 24), bool), foot_load=np.ones((T, 2)),
                    pressure_offset=np.full(T, 0.5), metadata={"x": 1})
    path = save_human(m, tmp_path / "m.npz")
    back = load_human(path)
    np.testing.assert_allclose(back.joints, m.joints, atol=1e-6)
    assert back.contact.all() and back.metadata["x"] == 1 and back.fps == 30.0
    est = load_human(path, format="estimate")
    assert est.metadata["format"] == "estimate"
    with pytest.raises(ValueError, match="neither AMASS"):
        np.savez(tmp_path / "junk.npz", a=np.zeros(3))
        load_human(tmp_path / "junk.npz")


def test_convert_cli_walks_a_folder_with_progress_and_names_bad_files(tmp_path, capsys, monkeypatch):
    from pmx.data.__main__ import main
    monkeypatch.setenv("PMX_PROGRESS", "1")              # force the bar (stderr is no terminal here)
    root = tmp_path / "data"
    write_small(root / "mp")                           # a MotionPRO sequence (its npz files are no motions)
    T = 12
    (root / "amass" / "s1").mkdir(parents=True)
    np.savez(root / "amass" / "s1" / "walk_poses.npz", poses=np.zeros((T, 156)),
             trans=np.c_[np.zeros(T), np.zeros(T), np.full(T, 0.9)], mocap_framerate=np.array(60.0))
    np.savez(root / "amass" / "s1" / "shape.npz", betas=np.zeros(16))   # AMASS subject shape: skipped
    out = tmp_path / "out"
    assert main(["convert", str(root), "--out", str(out), "--fps", "30"]) == 0
    cap = capsys.readouterr()
    assert "converted 2/2 motions" in cap.out and "convert [" in cap.err and "2/2" in cap.err
    a = load_human(out / "data" / "amass" / "s1" / "walk_poses.npz")
    assert a.fps == 30.0 and a.num_frames == 6 and a.contact_source == "geometry"
    mp = load_human(out / "data" / "mp" / "20240101" / "s01" / "walk.npz")
    assert mp.contact_source == "mat" and mp.pressure.shape == (8, 40, 32) and mp.mat == SMALL_MAT
    np.savez(root / "amass" / "s1" / "broken.npz", poses=np.zeros((T, 156)), trans=np.zeros((T, 3)))
    assert main(["convert", str(root), "--out", str(out)]) == 2          # stops at the bad file, names it
    assert "broken.npz: no frame rate" in capsys.readouterr().err
    assert main(["convert", str(root), "--out", str(out), "--keep-going"]) == 1
    cap = capsys.readouterr()
    assert "converted 2/3" in cap.out and "failed:" in cap.err and "broken.npz: no frame rate" in cap.err


def test_progress_prints_deciles_when_not_a_terminal():
    buf = io.StringIO()
    assert list(progress(range(20), desc="conv", file=buf, enabled=True)) == list(range(20))
    lines = buf.getvalue().strip().splitlines()
    assert len(lines) == 11 and " 1/20 " in lines[0] and lines[-1].startswith("conv [") and "20/20" in lines[-1]
