"""``--video``: the human (capsule skeleton) beside its G1 retarget, same camera framing, contacts captioned.

The human is drawn by ``pmx.data.render.BodyRenderer`` (one capsule per SMPL bone, the synthetic-RGB
renderer), the robot by ``pmx.eval.video.render_frames`` (the evaluation's offscreen G1 renderer).
Both sides use one ``pmx.eval.video.FreeCamera`` setting (distance, azimuth, elevation, field of view)
that follows each body's own pelvis (horizontal position averaged over ``FOLLOW_S``, fixed height),
so the two are framed identically although the robot is smaller and its clip starts at the origin;
the azimuth looks at the front-left of the first frame's heading. The human side is built as a
``CameraTrack`` from ``FreeCamera.pose`` (pinhole of the same vertical field of view), so the two
projections agree (tested).

Captions: human side ``t``, each foot's contact mode from the human's labels (flat / heel off /
toes up / swing); robot side the carried ``foot_contact``, the pressure offset o_ref and the height
of each robot foot's lowest sole point (mm).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pmx.data.contacts import foot_contact_from_joints
from pmx.data.render import BodyRenderer, CameraTrack
from pmx.data.resample import resample_human
from pmx.eval.video import (FreeCamera, check_video_path, follow_path, heading_yaw, intrinsics, render_frames,
                            write_video)
from pmx.motion import build, kinematics
from pmx.retarget import ground

FOLLOW_S = 0.5          # s, moving average of the pelvis path the camera follows
VIEW_ANGLE_DEG = 45.0   # camera placed this far from straight ahead (towards the body's left)


def follow_camera(pelvis, yaw: float, fps: float, distance=3.0, elevation_deg=-12.0,
                  fovy_deg=45.0) -> FreeCamera:
    """``FreeCamera`` following pelvis positions (T, 3): smoothed horizontal path, median height."""
    p = np.asarray(pelvis, dtype=np.float64)
    look = np.concatenate([follow_path(p[:, :2], fps, FOLLOW_S), np.full((len(p), 1), float(np.median(p[:, 2])))], -1)
    az = np.degrees(yaw) + 180.0 + VIEW_ANGLE_DEG
    return FreeCamera(look, distance=distance, azimuth_deg=float(az), elevation_deg=elevation_deg,
                      fovy_deg=fovy_deg)


def camera_track(cam: FreeCamera, num_frames: int, width: int, height: int):
    """``pmx.data.render.CameraTrack`` of ``cam`` (pinhole, square pixels, centred principal point)."""

    K = intrinsics(cam.fovy_deg, width, height)
    poses = [cam.pose(t) for t in range(num_frames)]
    pos = np.stack([p for p, _ in poses])
    R = np.stack([r for _, r in poses])
    return CameraTrack(K, R, -np.einsum("tij,tj->ti", R, pos), pos, int(width), int(height))


def _caption(img: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw

    im = Image.fromarray(img)
    ImageDraw.Draw(im).text((8, 6), text, fill=(255, 255, 255))
    return np.asarray(im)


def _aligned_human(human, motion):
    if abs(float(human.fps) - float(motion.fps)) > 1e-9:

        human = resample_human(human, motion.fps)
    if human.num_frames != motion.num_frames:
        raise ValueError(f"{human.source}: {human.num_frames} human frames at {motion.fps:g} fps but the "
                         f"motion has {motion.num_frames}; pass the human that was retargeted")
    return human


def human_modes(human, motion) -> np.ndarray:
    """(T, 2) contact modes (``ground.contact_modes``) of the human, on the motion's frames."""
    if human.contact is None:
        return np.where(np.asarray(motion.foot_contact, bool), ground.FLAT, ground.SWING)
    return ground.contact_modes(human.contact, foot_contact_from_joints(human.contact))


def render_retarget(human, motion, width: int = 320, height: int = 240, stride: int = 1,
                    progress=None) -> np.ndarray:
    """Frames (N, height, 2 * width, 3) uint8: human (left) beside the G1 ``motion`` (right).

    ``human`` is the ``HumanMotion`` that was retargeted (resampled to the motion's rate here)."""

    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    human = _aligned_human(human, motion)
    T, fps = motion.num_frames, float(motion.fps)
    rp, rq, jp = build.root_trajectory(motion)
    qpos = kinematics.make_qpos(rp, rq, jp)
    yaw = heading_yaw(rq[0])
    robot_cam = follow_camera(rp, yaw, fps)
    human_cam = follow_camera(np.asarray(human.joints)[:, 0], yaw, fps)
    bottom = kinematics.sole_bottom_height(build.motion_kinematics(motion).sole_pos_w)     # (T, 2)
    fc = np.asarray(motion.foot_contact, bool)
    offset = motion.pressure_offset
    modes = human_modes(human, motion)
    names = ground.MODE_NAMES

    def robot_caption(t):
        o = "" if offset is None else f" o_ref {float(offset[t]):.2f}"
        return (f"L{'*' if fc[t, 0] else '-'} {1000 * bottom[t, 0]:.0f}mm R{'*' if fc[t, 1] else '-'} "
                f"{1000 * bottom[t, 1]:.0f}mm{o}")

    robot = render_frames(qpos, None, width=width, height=height, labels=("G1", ""), caption=robot_caption,
                          stride=stride, camera=robot_cam)
    idx = list(range(0, T, stride))
    human_frames = np.empty_like(robot[..., :width, :])
    track = camera_track(human_cam, T, width, height)
    track = track._replace(R=track.R[idx], t=track.t[idx], position=track.position[idx])
    with BodyRenderer(np.asarray(human.joints)[idx], human.height, track, None) as r:
        for k, t in enumerate(idx):
            human_frames[k] = _caption(r.render(k), f"human t {t / fps:.2f}s L {names[int(modes[t, 0])]} "
                                                    f"R {names[int(modes[t, 1])]}")
            if progress is not None:
                progress(k + 1, len(idx))
    return np.concatenate([human_frames, robot], axis=2)


def write_retarget_video(human, motion, path, width: int = 320, height: int = 240, stride: int = 1,
                         progress=None) -> Path:
    """Render (``render_retarget``) and write ``path`` (.mp4 or .gif) at ``motion.fps / stride``."""
    path = check_video_path(path)
    frames = render_retarget(human, motion, width, height, stride, progress)
    return write_video(frames, path, float(motion.fps) / stride)
