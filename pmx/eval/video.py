"""Offscreen videos of evaluation trials: the robot (left) beside its reference motion (right).

Rendering uses MuJoCo's own offscreen renderer on the ``render`` scene (the training bodies plus the
upstream visual meshes). On a headless machine set ``MUJOCO_GL=egl``: with Mesa installed (the
``libegl1``/``libgl1-mesa-dri`` packages of most Linux images) EGL falls back to the ``swrast``
software driver, so no GPU or X server is needed (importing ``pmx`` sets ``MUJOCO_GL=egl`` when
it is unset and there is no display). ``.gif`` is written with Pillow, ``.mp4`` (H.264) with the ffmpeg binary that the
``imageio-ffmpeg`` package ships; both are installed by ``make setup``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from pmx.g1 import scene as g1_scene

VIDEO_SUFFIXES = (".mp4", ".gif")
# the videos' default frame stride (``pmx.eval policy`` and ``pmx.retarget --video-stride``): every
# other 50 Hz frame, a 25 fps video at half the rendering time
VIDEO_STRIDE = 2


@dataclass(frozen=True)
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


def check_video_path(path) -> Path:
    path = Path(path)
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise ValueError(f"{path}: video must end in .mp4 or .gif")
    if not path.parent.exists():
        raise ValueError(f"{path}: folder {path.parent} does not exist")
    return path


def _label(frame: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw
    img = Image.fromarray(frame)
    ImageDraw.Draw(img).text((8, 6), text, fill=(255, 255, 255))
    return np.asarray(img)


Quality = Literal["fast", "high"]   # render_frames: fast (no shadows, reflections, multisampling) or the scene's own


def render_frames(qpos: np.ndarray, ref_qpos: np.ndarray | None = None, width: int = 480, height: int = 360,
                  labels: tuple[str, str] = ("policy", "reference"), caption=None, stride: int = 1,
                  quality: Quality = "fast", camera: "str | FreeCamera | None" = None) -> np.ndarray:
    """RGB frames (N, height, width or 2*width, 3) uint8 of ``qpos`` (T, nq), beside ``ref_qpos``.

    Both sides use the ``track`` camera of the render scene (it follows the centre of mass), or
    ``camera``: another camera of the scene by name, or a ``FreeCamera`` (its field of view replaces
    the scene's free-camera ``fovy``; a per-frame ``lookat`` is indexed by frame).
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
    if qpos.ndim != 2 or qpos.shape[1] != model.nq:
        raise ValueError(f"qpos has shape {qpos.shape}; the render scene needs (T, {model.nq})")
    free = isinstance(camera, FreeCamera)
    if free:
        model.vis.global_.fovy = float(camera.fovy_deg)
    data = mujoco.MjData(model)
    fast = quality == "fast"
    if fast:
        model.vis.quality.offsamples = 0
    renderer = mujoco.Renderer(model, height=height, width=width)
    cam = None if free else model.camera("track" if camera is None else camera).id
    frames = []
    try:
        for t in range(0, qpos.shape[0], stride):
            sides = []
            for k, seq in enumerate((qpos, ref_qpos)):
                if seq is None:
                    continue
                data.qpos[:] = seq[min(t, seq.shape[0] - 1)]
                mujoco.mj_forward(model, data)
                renderer.update_scene(data, camera=camera.mjv_camera(t) if free else cam)
                if fast:
                    renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
                    renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
                img = renderer.render().copy()
                text = labels[k] + (f"  {caption(t)}" if (caption is not None and k == 0) else "")
                sides.append(_label(img, text))
            frames.append(np.concatenate(sides, axis=1))
    finally:
        renderer.close()
    return np.stack(frames)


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
        writer.send(None)
        for f in frames:
            writer.send(np.ascontiguousarray(f))
        writer.close()
    return path
