"""Offscreen videos of evaluation trials: the robot (left) beside its reference motion (right).

Rendering uses MuJoCo's own offscreen renderer on the ``render`` scene (the training bodies plus the
upstream visual meshes). On a headless machine set ``MUJOCO_GL=egl``: with Mesa installed (the
``libegl1``/``libgl1-mesa-dri`` packages of most Linux images) EGL falls back to the ``swrast``
software driver, so no GPU or X server is needed (importing ``pmx`` sets ``MUJOCO_GL=egl`` when
it is unset and there is no display). ``.gif`` is written with Pillow, ``.mp4`` (H.264) with the ffmpeg binary that the
``imageio-ffmpeg`` package ships; both are installed by ``make setup``.

The default camera of each side (``robot_cameras``) follows its robot and frames it whole: it looks
at the robot's horizontal path averaged over ``FOLLOW_S`` and at the middle of the height the robot's
visible geoms span over the whole sequence, from the front-left of the first frame's heading
(``VIEW_ANGLE_DEG``), slightly from above (``ELEVATION_DEG``), at the smallest distance that keeps
every corner of every visible robot geom's bounding box (``robot_points``) of every frame inside
``FILL`` of the image, feet to raised hands, for the image's aspect ratio. Both sides get the same
distance, so the policy and its reference are drawn at one scale.
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from pathlib import Path
from typing import Literal

import numpy as np

from pmx.control_rate import CONTROL_FPS
from pmx.g1 import scene as g1_scene

VIDEO_SUFFIXES = (".mp4", ".gif")
FOLLOW_S = 1.0          # s, moving average of the root path the default camera follows
VIEW_ANGLE_DEG = 30.0   # the default camera sits this far from straight ahead of the robot (towards its left)
ELEVATION_DEG = -10.0   # and looks this much down
FILL = 0.9              # the robot's bounding box stays within this fraction of the image, each way
MIN_DEPTH = 0.3         # m, no point of the robot nearer the camera than this
# the videos' default frame stride (``pmx.eval policy`` and ``pmx.retarget --video-stride``): every
# other 50 Hz frame, a 25 fps video at half the rendering time
VIDEO_STRIDE = 2


@dataclasses.dataclass(frozen=True)
class FreeCamera:
    """A MuJoCo free camera (``mjCAMERA_FREE``): it looks at ``lookat`` ((3,) or per frame (T, 3), m,
    world) from ``distance`` m, along the horizontal direction ``azimuth_deg`` (from +x towards +y)
    tilted by ``elevation_deg`` (negative looks down), with vertical field of view ``fovy_deg``."""

    lookat: np.ndarray
    distance: float = 3.0
    azimuth_deg: float = 90.0
    elevation_deg: float = -15.0
    fovy_deg: float = 45.0

    def lookat_at(self, t: int) -> np.ndarray:
        la = np.asarray(self.lookat, dtype=np.float64)
        return la if la.ndim == 1 else la[min(t, la.shape[0] - 1)]

    def forward(self) -> np.ndarray:
        az, el = np.deg2rad(self.azimuth_deg), np.deg2rad(self.elevation_deg)
        return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])

    def pose(self, t: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(position (3,), R (3, 3)) at frame t, ``x_cam = R @ (x - position)`` with OpenCV axes
        (x right, y down, z forward), the convention of ``pmx.data.render.CameraTrack``."""
        fwd = self.forward()
        right = np.cross(fwd, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        return self.lookat_at(t) - self.distance * fwd, np.stack([right, np.cross(fwd, right), fwd])

    def mjv_camera(self, t: int = 0):
        import mujoco
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = self.lookat_at(t)
        cam.distance, cam.azimuth, cam.elevation = self.distance, self.azimuth_deg, self.elevation_deg
        return cam


def follow_path(xy: np.ndarray, fps: float, seconds: float = FOLLOW_S) -> np.ndarray:
    """(T, D) ``xy`` averaged over a window of ``seconds`` centred on each frame (the ends padded
    with the first and last rows): the path a following camera looks at."""
    xy = np.asarray(xy, dtype=np.float64)
    h = max(1, int(round(seconds * fps))) // 2
    pad = np.concatenate([np.repeat(xy[:1], h, 0), xy, np.repeat(xy[-1:], h, 0)])
    kern = np.ones(2 * h + 1) / (2 * h + 1)
    return np.stack([np.convolve(pad[:, k], kern, mode="valid") for k in range(xy.shape[1])], -1)


def heading_yaw(quat_wxyz) -> float:
    """The heading (rad, from +x towards +y) of a w x y z body orientation: its x axis in the ground plane."""
    w, x, y, z = (float(c) for c in np.asarray(quat_wxyz, dtype=np.float64))
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def intrinsics(fovy_deg: float, width: int, height: int) -> np.ndarray:
    """(3, 3) pinhole matrix of a camera of vertical field of view ``fovy_deg`` (square pixels,
    centred principal point), as MuJoCo renders a ``width`` x ``height`` image."""
    f = 0.5 * height / np.tan(0.5 * np.deg2rad(fovy_deg))
    return np.array([[f, 0.0, 0.5 * width], [0.0, f, 0.5 * height], [0.0, 0.0, 1.0]])


def robot_points(model, qpos: np.ndarray) -> np.ndarray:
    """(T, 8 G, 3) world positions of the corners of the bounding boxes (``geom_aabb``) of the G
    robot geoms drawn by default (not the world body's, groups MuJoCo shows by default) at each of
    ``qpos``'s frames (forward kinematics only)."""
    import mujoco
    shown = np.asarray(mujoco.MjvOption().geomgroup, bool)
    geoms = np.array([g for g in range(model.ngeom)
                      if model.geom_bodyid[g] > 0 and shown[min(int(model.geom_group[g]), len(shown) - 1)]])
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], np.float64)
    aabb = model.geom_aabb[geoms]
    local = aabb[:, None, :3] + signs[None] * aabb[:, None, 3:]          # (G, 8, 3) in each geom's frame
    data = mujoco.MjData(model)
    out = np.empty((qpos.shape[0], len(geoms) * 8, 3))
    for t, q in enumerate(np.asarray(qpos, np.float64)):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        rot = data.geom_xmat[geoms].reshape(-1, 3, 3)
        out[t] = (data.geom_xpos[geoms][:, None] + np.einsum("gij,gkj->gki", rot, local)).reshape(-1, 3)
    return out


def framing_distance(cam: "FreeCamera", points: np.ndarray, width: int, height: int, fill: float = FILL) -> float:
    """The smallest distance at which ``cam`` (its lookat, angles and field of view) keeps every
    point of ``points`` (T, N, 3; frame t seen from frame t's camera) inside ``fill`` of a ``width`` x
    ``height`` image. In the camera frame a point is ``q + (0, 0, d)`` with ``q`` independent of the
    distance ``d``, so each point bounds ``d`` from below in closed form."""
    _, rot = cam.pose(0)
    look = np.stack([cam.lookat_at(t) for t in range(points.shape[0])])
    q = np.einsum("ij,tnj->tni", rot, points - look[:, None])
    tan_y = np.tan(0.5 * np.deg2rad(cam.fovy_deg)) * fill
    tan_x = tan_y * width / height
    need = np.maximum(np.abs(q[..., 0]) / tan_x, np.abs(q[..., 1]) / tan_y) - q[..., 2]
    return float(max(need.max(), (MIN_DEPTH - q[..., 2]).max()))


def robot_cameras(sequences, width: int, height: int, fps: float, model=None) -> list["FreeCamera"]:
    """One ``FreeCamera`` per qpos sequence (T, nq) of ``sequences`` that follows that robot and frames
    it whole (the module doc), all at one distance and angle: the heading of the first sequence's
    first frame, the height span of all of them."""
    if model is None:
        model = g1_scene.load_model("render")
    seqs = [np.asarray(s, np.float64) for s in sequences]
    points = [robot_points(model, s) for s in seqs]
    z_lo = min(float(p[..., 2].min()) for p in points)
    z_hi = max(float(p[..., 2].max()) for p in points)
    az = np.degrees(heading_yaw(seqs[0][0, 3:7])) + 180.0 + VIEW_ANGLE_DEG
    cams = [FreeCamera(np.concatenate([follow_path(s[:, :2], fps), np.full((len(s), 1), 0.5 * (z_lo + z_hi))], -1),
                       distance=1.0, azimuth_deg=float(az), elevation_deg=ELEVATION_DEG) for s in seqs]
    d = max(framing_distance(c, p, width, height) for c, p in zip(cams, points))
    return [dataclasses.replace(c, distance=d) for c in cams]


def check_video_path(path, suffixes=VIDEO_SUFFIXES, what: str = "video") -> Path:
    path = Path(path)
    if path.suffix.lower() not in suffixes:
        raise ValueError(f"{path}: {what} must end in {' or '.join(suffixes)}")
    if not path.parent.exists():
        raise ValueError(f"{path}: folder {path.parent} does not exist")
    return path


def highest_frame(qpos: np.ndarray, model=None) -> int:
    """The frame of ``qpos`` (T, nq) at which the robot's drawn geoms reach highest (``robot_points``):
    the still that shows the whole framing, feet to raised hands."""
    model = g1_scene.load_model("render") if model is None else model
    return int(np.argmax(robot_points(model, qpos)[..., 2].max(axis=1)))


def write_still(frame: np.ndarray, path) -> Path:
    """Write one frame (H, W, 3) uint8 as a PNG (Pillow, optimised)."""
    from PIL import Image
    path = check_video_path(path, (".png",), "a still")
    Image.fromarray(frame).save(path, optimize=True)
    return path


def _label(frame: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw
    img = Image.fromarray(frame)
    ImageDraw.Draw(img).text((8, 6), text, fill=(255, 255, 255))
    return np.asarray(img)


Quality = Literal["fast", "high"]   # render_frames: fast (no shadows, reflections, multisampling) or the scene's own


def render_frames(qpos: np.ndarray, ref_qpos: np.ndarray | None = None, width: int = 480, height: int = 360,
                  labels: tuple[str, str] = ("policy", "reference"), caption=None, stride: int = 1,
                  quality: Quality = "fast", camera: "str | FreeCamera | None" = None,
                  fps: float = CONTROL_FPS, frames=None) -> np.ndarray:
    """RGB frames (N, height, width or 2*width, 3) uint8 of ``qpos`` (T, nq), beside ``ref_qpos``:
    every ``stride``-th frame, or the frame indices ``frames`` (the cameras are the whole sequences'
    either way, so a still is framed as the video is).

    By default each side has its own camera that follows its robot and frames it whole
    (``robot_cameras``; ``fps``: the sequences' frame rate, for the path the camera follows); or
    ``camera``: a camera of the render scene by name (its ``track`` camera follows the centre of mass
    at a fixed offset), or a ``FreeCamera`` for both sides (its field of view replaces the scene's
    free-camera ``fovy``; a per-frame ``lookat`` is indexed by frame).
    ``caption(t) -> str`` adds a per-frame line (e.g. time and contact state) to the left side.
    ``quality="fast"`` turns off shadows, reflections and multisampling, which dominate the cost of
    Mesa's software renderer (about 0.1 s instead of 0.8 s per 480x360 view on a 2-core CPU);
    ``"high"`` keeps the scene's own settings (fine on a GPU).
    """
    if quality not in ("fast", "high"):
        raise ValueError(f"quality must be 'fast' or 'high', got {quality!r}")
    import mujoco

    if os.environ.get("MUJOCO_GL", "glfw").lower() in ("glfw", "") and not os.environ.get("DISPLAY"):
        raise RuntimeError("offscreen rendering needs MUJOCO_GL=egl (or osmesa) on a machine without a "
                           "display, set before mujoco is first imported (importing pmx first does it)")
    model = g1_scene.load_model("render")
    seqs = [s for s in (qpos, ref_qpos) if s is not None]
    for s in seqs:
        if s.ndim != 2 or s.shape[1] != model.nq:
            raise ValueError(f"qpos has shape {s.shape}; the render scene needs (T, {model.nq})")
    if camera is None:
        cams = robot_cameras(seqs, width, height, fps, model)
    elif isinstance(camera, FreeCamera):
        cams = [camera] * len(seqs)
    else:
        cams = [model.camera(camera).id] * len(seqs)
    if isinstance(cams[0], FreeCamera):
        model.vis.global_.fovy = float(cams[0].fovy_deg)
    data = mujoco.MjData(model)
    fast = quality == "fast"
    if fast:
        model.vis.quality.offsamples = 0
    renderer = mujoco.Renderer(model, height=height, width=width)
    out = []
    try:
        for t in (range(0, qpos.shape[0], stride) if frames is None else frames):
            sides = []
            for k, (seq, cam) in enumerate(zip(seqs, cams)):
                data.qpos[:] = seq[min(t, seq.shape[0] - 1)]
                mujoco.mj_forward(model, data)
                renderer.update_scene(data, camera=cam.mjv_camera(t) if isinstance(cam, FreeCamera) else cam)
                if fast:
                    renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
                    renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
                img = renderer.render().copy()
                text = labels[k] + (f"  {caption(t)}" if (caption is not None and k == 0) else "")
                sides.append(_label(img, text))
            out.append(np.concatenate(sides, axis=1))
    finally:
        renderer.close()
    return np.stack(out)


def write_video(frames: np.ndarray, path, fps: float) -> Path:
    """Write frames (N, H, W, 3) uint8 as .gif (Pillow) or .mp4 (imageio-ffmpeg)."""
    path = check_video_path(path)
    if path.suffix.lower() == ".gif":
        from PIL import Image
        imgs = [Image.fromarray(f) for f in frames]
        imgs[0].save(path, save_all=True, append_images=imgs[1:], duration=int(round(1000.0 / fps)), loop=0)
    else:
        import imageio_ffmpeg
        h, w = frames.shape[1:3]
        writer = imageio_ffmpeg.write_frames(str(path), (w, h), fps=fps, codec="libx264",
                                             pix_fmt_out="yuv420p", macro_block_size=8, quality=7)
        with warnings.catch_warnings():   # jax's warning about forking a threaded process: ffmpeg is exec'd at once
            warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called", category=RuntimeWarning)
            writer.send(None)
        for f in frames:
            writer.send(np.ascontiguousarray(f))
        writer.close()
    return path
