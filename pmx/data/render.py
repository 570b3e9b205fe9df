"""RGB frames, 2D keypoints, boxes and occlusion of a posed SMPL skeleton seen by a calibrated camera.

The body is drawn offscreen by MuJoCo (``mujoco.Renderer``; set ``MUJOCO_GL=egl`` without a display):
one capsule per SMPL bone (parent joint -> joint, radii as fractions of body height), a head sphere,
a checkered floor and the pressure mat as a dark rectangle at z = 0. Each bone is a mocap body posed
from the joint positions alone, so the picture agrees with the keypoints exactly.

Camera convention (what is stored with a sequence): a pinhole with OpenCV intrinsics
``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` in pixels (u right, v down, pixel centres at
integer + 0.5), and per-frame extrinsics ``x_cam = R @ x_world + t`` (camera x right, y down, z along
the optical axis). MuJoCo is given the same camera through ``focalpixel``/``principalpixel``
(``principalpixel = (W/2 - cx, H/2 - cy)``), so ``project`` and the renderer agree (tested).

Camera-height drift: the camera rises by ``drift_m`` over the sequence along a smooth ramp
``0.5 (1 - cos(pi t / (T-1)))`` keeping its orientation (a tripod being raised, not re-aimed).

Occlusion: image-space rectangles of solid colour laid over the person for spans of frames; the
events (frames, rectangle, colour) go into the sequence metadata and ``occlusion_mask`` rebuilds the
per-pixel mask from them. Joints under a rectangle are marked not visible in the 2D keypoints.
"""

from __future__ import annotations

import dataclasses
import os
from typing import NamedTuple

import numpy as np

from pmx import rotations
from pmx.body.smpl_tree import JOINT_INDEX, JOINT_NAMES, NUM_JOINTS, PARENTS

# Bone radii as fractions of body height, keyed by the child joint of each bone.
_RADIUS = {
    "left_hip": 0.042, "right_hip": 0.042, "spine1": 0.062, "left_knee": 0.036, "right_knee": 0.036,
    "spine2": 0.064, "left_ankle": 0.027, "right_ankle": 0.027, "spine3": 0.066, "left_foot": 0.020,
    "right_foot": 0.020, "neck": 0.030, "left_collar": 0.034, "right_collar": 0.034, "head": 0.028,
    "left_shoulder": 0.030, "right_shoulder": 0.030, "left_elbow": 0.024, "right_elbow": 0.024,
    "left_wrist": 0.019, "right_wrist": 0.019, "left_hand": 0.017, "right_hand": 0.017,
}
HEAD_RADIUS = 0.058          # fraction of height
HEAD_ABOVE_JOINT = 0.045     # head sphere centre beyond the head joint along neck -> head

_SHIRT, _SKIN, _SHOE = (0.20, 0.38, 0.70), (0.86, 0.66, 0.52), (0.10, 0.10, 0.12)
_TROUSER_L, _TROUSER_R = (0.28, 0.30, 0.45), (0.42, 0.30, 0.30)


def _bone_colour(child: str) -> tuple[float, float, float]:
    if child in ("left_foot", "right_foot"):
        return _SHOE
    if child in ("left_hip", "left_knee", "left_ankle"):
        return _TROUSER_L
    if child in ("right_hip", "right_knee", "right_ankle"):
        return _TROUSER_R
    if child in ("spine1", "spine2", "spine3", "left_collar", "right_collar", "left_shoulder",
                 "right_shoulder", "left_elbow", "right_elbow"):
        return _SHIRT
    return _SKIN


BONES: tuple[tuple[int, int], ...] = tuple((PARENTS[i], i) for i in range(1, NUM_JOINTS))


@dataclasses.dataclass(frozen=True)
class CameraConfig:
    """A static pinhole camera looking at the subject (distances in m, angles in degrees, pixels)."""

    width: int = 160
    height: int = 120
    fovy_deg: float = 50.0            # vertical field of view, used when focal_px is None
    focal_px: float | None = None     # fx = fy in pixels; overrides fovy_deg
    principal_px: tuple[float, float] | None = None   # (cx, cy); None: image centre
    distance_m: float = 3.6           # horizontal distance from the target
    camera_height_m: float = 1.3      # height above the floor at the first frame
    azimuth_deg: float = 20.0         # position angle around the target, from +x towards +y
    target: tuple[float, float, float] = (0.0, 0.0, 0.85)   # look-at point at the first frame
    drift_m: float = 0.0              # camera height change over the sequence

    def intrinsics(self) -> np.ndarray:
        f = self.focal_px if self.focal_px is not None else \
            0.5 * self.height / np.tan(0.5 * np.deg2rad(self.fovy_deg))
        cx, cy = self.principal_px if self.principal_px is not None else (0.5 * self.width, 0.5 * self.height)
        return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])


class CameraTrack(NamedTuple):
    """A calibrated camera over T frames: ``x_cam = R[t] @ x_world + t[t]`` (OpenCV axes)."""

    K: np.ndarray          # (3, 3)
    R: np.ndarray          # (T, 3, 3) world -> camera rotation
    t: np.ndarray          # (T, 3)
    position: np.ndarray   # (T, 3) camera centre in the world
    width: int
    height: int

    def to_npz_dict(self) -> dict:
        return {"K": self.K, "R": self.R, "t": self.t, "position": self.position,
                "image_size": np.array([self.width, self.height])}


def drift_ramp(num_frames: int) -> np.ndarray:
    """Smooth 0 -> 1 ramp over the sequence (T,): 0.5 (1 - cos(pi t / (T - 1)))."""
    if num_frames <= 1:
        return np.zeros(num_frames)
    return 0.5 * (1.0 - np.cos(np.pi * np.arange(num_frames) / (num_frames - 1)))


def camera_track(cfg: CameraConfig, num_frames: int, centre_xy=(0.0, 0.0)) -> CameraTrack:
    """The camera of ``cfg`` aimed at ``target`` (shifted by ``centre_xy``), with height drift."""
    if cfg.width < 8 or cfg.height < 8:
        raise ValueError(f"image size {cfg.width}x{cfg.height} is too small (at least 8x8)")
    target = np.array(cfg.target, dtype=np.float64) + np.array([centre_xy[0], centre_xy[1], 0.0])
    az = np.deg2rad(cfg.azimuth_deg)
    pos0 = target + np.array([cfg.distance_m * np.cos(az), cfg.distance_m * np.sin(az), 0.0])
    pos0[2] = cfg.camera_height_m
    fwd = target - pos0
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    if np.linalg.norm(right) < 1e-6:
        raise ValueError("camera looks straight down or up; place it beside the target")
    right /= np.linalg.norm(right)
    down = np.cross(fwd, right)
    R0 = np.stack([right, down, fwd])                      # rows: camera axes in world
    pos = np.repeat(pos0[None], num_frames, axis=0)
    pos[:, 2] += cfg.drift_m * drift_ramp(num_frames)
    R = np.repeat(R0[None], num_frames, axis=0)
    t = -np.einsum("tij,tj->ti", R, pos)
    return CameraTrack(cfg.intrinsics(), R, t, pos, cfg.width, cfg.height)


def project(points, cam: CameraTrack) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole projection of world points (T, N, 3) -> pixels (T, N, 2) and depth (T, N) (m)."""
    p = np.asarray(points, dtype=np.float64)
    pc = np.einsum("tij,tnj->tni", cam.R, p) + cam.t[:, None, :]
    z = pc[..., 2]
    zs = np.where(np.abs(z) < 1e-9, 1e-9, z)
    u = cam.K[0, 0] * pc[..., 0] / zs + cam.K[0, 2]
    v = cam.K[1, 1] * pc[..., 1] / zs + cam.K[1, 2]
    return np.stack([u, v], axis=-1), z


def _quat_z_to(d):
    """Unit quaternions (w x y z) (..., 4) rotating +z onto unit directions d (..., 3)."""
    z = np.broadcast_to(np.array([0.0, 0.0, 1.0]), d.shape)
    return rotations.mat_to_quat(rotations.rotation_between_vectors(z, d))


class BodyPrimitives(NamedTuple):
    """Per-frame poses of the drawn primitives (capsules for the bones, then the head sphere)."""

    pos: np.ndarray        # (T, B+1, 3) centres
    quat: np.ndarray       # (T, B+1, 4)
    half_length: np.ndarray  # (T, B) capsule half lengths
    radius: np.ndarray     # (B+1,) radii


def body_primitives(joints, height: float) -> BodyPrimitives:
    """Capsules between parent and child joints plus the head sphere, from joints (T, 24, 3)."""
    j = np.asarray(joints, dtype=np.float64)
    par = np.array([p for p, _ in BONES])
    chi = np.array([c for _, c in BONES])
    a, b = j[:, par], j[:, chi]
    vec = b - a
    length = np.linalg.norm(vec, axis=-1)
    d = vec / np.maximum(length, 1e-9)[..., None]
    d = np.where(length[..., None] > 1e-9, d, np.array([0.0, 0.0, 1.0]))
    head, neck = j[:, JOINT_INDEX["head"]], j[:, JOINT_INDEX["neck"]]
    hd = head - neck
    hd = hd / np.maximum(np.linalg.norm(hd, axis=-1, keepdims=True), 1e-9)
    head_c = head + HEAD_ABOVE_JOINT * height * hd
    pos = np.concatenate([0.5 * (a + b), head_c[:, None]], axis=1)
    quat = np.concatenate([_quat_z_to(d), np.tile([1.0, 0, 0, 0], (j.shape[0], 1, 1))], axis=1)
    radius = np.array([_RADIUS[_name(c)] * height for _, c in BONES] + [HEAD_RADIUS * height])
    return BodyPrimitives(pos, quat, 0.5 * length, radius)


def _name(i: int) -> str:
    return JOINT_NAMES[i]


def bounding_boxes(joints, cam: CameraTrack, height: float) -> np.ndarray:
    """Person boxes (T, 6) rows ``[frame, x1, y1, x2, y2, score]`` (pixels, clipped to the image)
    from the projected primitive extents (bone end points and head sphere padded by their projected
    radii); score is the fraction of the unclipped box inside the image."""
    prim = body_primitives(joints, height)
    j = np.asarray(joints, dtype=np.float64)
    pts = np.concatenate([j, prim.pos[:, -1:]], axis=1)                        # (T, 25, 3)
    rad = np.concatenate([np.full(NUM_JOINTS, 0.03 * height), prim.radius[-1:]])
    # joints get the largest radius of the bones meeting there
    for k, (p, c) in enumerate(BONES):
        rad[p] = max(rad[p], prim.radius[k])
        rad[c] = max(rad[c], prim.radius[k])
    uv, z = project(pts, cam)
    r_px = cam.K[0, 0] * rad[None, :] / np.maximum(z, 1e-3)
    lo = (uv - r_px[..., None]).min(axis=1)
    hi = (uv + r_px[..., None]).max(axis=1)
    W, H = cam.width, cam.height
    clo = np.clip(lo, 0, [W, H])
    chi = np.clip(hi, 0, [W, H])
    full = np.prod(np.maximum(hi - lo, 1e-9), axis=-1)
    inside = np.prod(np.maximum(chi - clo, 0.0), axis=-1)
    T = j.shape[0]
    return np.concatenate([np.arange(T)[:, None], clo, chi, (inside / full)[:, None]], axis=1)


# ----------------------------------------------------------------------------------------- occlusion

def occlusion_events(num_frames: int, boxes, fraction: float, fps: float, seed: int = 0,
                     span_s: float = 0.6) -> list[dict]:
    """Random occluder rectangles covering about ``fraction`` of the frames, in spans of ~span_s.

    Each event: ``{"start", "stop" (exclusive), "x1", "y1", "x2", "y2" (pixels), "rgb"}``; the
    rectangle covers 35-60 % of the person box's width and 30-50 % of its height at the span start.
    """
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"occlusion fraction must be in [0, 1], got {fraction}")
    n_occ = int(round(fraction * num_frames))
    if n_occ == 0:
        return []
    rng = np.random.default_rng(seed)
    span = int(np.clip(round(span_s * fps), 1, n_occ))
    k = int(np.ceil(n_occ / span))
    seg = num_frames / k
    lengths = np.full(k, n_occ // k)
    lengths[: n_occ - lengths.sum()] += 1
    events = []
    b = np.asarray(boxes, dtype=np.float64)
    for i in range(k):
        lo, hi = int(np.floor(i * seg)), int(np.floor((i + 1) * seg))
        ln = int(min(lengths[i], hi - lo))
        start = lo + int(rng.integers(0, hi - lo - ln + 1))
        x1, y1, x2, y2 = b[start, 1:5]
        bw, bh = max(x2 - x1, 2.0), max(y2 - y1, 2.0)
        w, h = rng.uniform(0.35, 0.6) * bw, rng.uniform(0.3, 0.5) * bh
        ox, oy = x1 + rng.uniform(0, bw - w), y1 + rng.uniform(0, bh - h)
        events.append({"start": start, "stop": start + ln, "x1": float(ox), "y1": float(oy),
                       "x2": float(ox + w), "y2": float(oy + h),
                       "rgb": [int(c) for c in rng.integers(40, 200, size=3)]})
    return events


def occlusion_mask(events: list[dict], num_frames: int, width: int, height: int) -> np.ndarray:
    """(T, H, W) bool: pixels whose centre lies inside an occluder rectangle on that frame."""
    mask = np.zeros((num_frames, height, width), dtype=bool)
    uc, vc = np.arange(width) + 0.5, np.arange(height) + 0.5
    for e in events:
        rows = (vc >= e["y1"]) & (vc < e["y2"])
        cols = (uc >= e["x1"]) & (uc < e["x2"])
        mask[e["start"]:e["stop"]] |= (rows[:, None] & cols[None, :])[None]
    return mask


def apply_occlusion(frames: np.ndarray, events: list[dict]) -> np.ndarray:
    """Paint the occluder rectangles into frames (T, H, W, 3) uint8 (returns a new array)."""
    out = np.array(frames, copy=True)
    T, H, W = out.shape[:3]
    for e in events:
        m = occlusion_mask([e], T, W, H)
        out[m] = np.array(e["rgb"], dtype=np.uint8)
    return out


def keypoints_2d(joints, cam: CameraTrack, events: list[dict] | None = None) -> np.ndarray:
    """(T, 24, 3) ``[u, v, visible]``: projected joints; visible = in front of the camera, inside
    the image and not under an occluder rectangle."""
    uv, z = project(joints, cam)
    vis = (z > 0) & (uv[..., 0] >= 0) & (uv[..., 0] < cam.width) & (uv[..., 1] >= 0) & (uv[..., 1] < cam.height)
    # a joint is under an occluder when the centre of the pixel it falls in is (as in occlusion_mask)
    pc = np.floor(uv) + 0.5
    for e in events or []:
        inside = (pc[..., 0] >= e["x1"]) & (pc[..., 0] < e["x2"]) & (pc[..., 1] >= e["y1"]) & (pc[..., 1] < e["y2"])
        span = np.zeros(uv.shape[0], dtype=bool)
        span[e["start"]:e["stop"]] = True
        vis &= ~(inside & span[:, None])
    return np.concatenate([uv, vis[..., None].astype(np.float64)], axis=-1)


# ------------------------------------------------------------------------------------------ renderer

@dataclasses.dataclass(frozen=True)
class RenderConfig:
    msaa_samples: int = 0       # MuJoCo offscreen multisampling (4 costs ~3x on a software GL)
    shadows: bool = False       # shadow maps (~25x slower on a software GL)
    floor_rgb: tuple[float, float, float] = (0.62, 0.60, 0.56)
    mat_rgb: tuple[float, float, float] = (0.10, 0.12, 0.16)


def scene_xml(prim: BodyPrimitives, cam: CameraTrack, mat, cfg: RenderConfig = RenderConfig()) -> str:
    """MJCF of the scene: floor, mat rectangle (none when ``mat`` is None), one mocap body per
    primitive, the camera on a rig."""
    W, H = cam.width, cam.height
    fx, fy, cx, cy = cam.K[0, 0], cam.K[1, 1], cam.K[0, 2], cam.K[1, 2]
    f = cfg.floor_rgb
    m = cfg.mat_rgb
    if mat is None:   # no pressure mat in the scene (e.g. a mocap clip)
        mat_geom = ""
    else:
        mx = mat.origin_x + 0.5 * mat.rows * mat.cell_m
        my = mat.origin_y + 0.5 * mat.cols * mat.cell_m
        mat_geom = (f'<geom name="mat" type="box" pos="{mx:.4f} {my:.4f} 0.001" size="{0.5*mat.rows*mat.cell_m:.4f} '
                    f'{0.5*mat.cols*mat.cell_m:.4f} 0.001" rgba="{m[0]} {m[1]} {m[2]} 1" contype="0" conaffinity="0"/>')
    bodies = []
    for k, (_, c) in enumerate(BONES):
        rgb = _bone_colour(_name(c))
        bodies.append(f'<body name="bone{k}" mocap="true"><geom type="capsule" size="{prim.radius[k]:.4f} 0.1" '
                      f'rgba="{rgb[0]} {rgb[1]} {rgb[2]} 1" contype="0" conaffinity="0"/></body>')
    bodies.append(f'<body name="headsphere" mocap="true"><geom type="sphere" size="{prim.radius[-1]:.4f}" '
                  f'rgba="{_SKIN[0]} {_SKIN[1]} {_SKIN[2]} 1" contype="0" conaffinity="0"/></body>')
    # MuJoCo camera axes in the world: x right, y up, looking along -z.
    right, up = cam.R[0, 0], -cam.R[0, 1]
    return f"""<mujoco model="pmx_synth">
  <visual><global offwidth="{W}" offheight="{H}"/>
    <quality shadowsize="{4096 if cfg.shadows else 0}" offsamples="{int(cfg.msaa_samples)}"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.45 0.45 0.45"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="64" height="64"
      rgb1="{f[0]} {f[1]} {f[2]}" rgb2="{f[0]*0.85:.3f} {f[1]*0.85:.3f} {f[2]*0.85:.3f}"/>
    <material name="floor" texture="grid" texrepeat="8 8"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.75 0.78 0.82" rgb2="0.45 0.47 0.52" width="32" height="32"/>
  </asset>
  <worldbody>
    <light directional="true" pos="0 0 4" dir="-0.3 0.2 -1" diffuse="0.5 0.5 0.5" castshadow="{'true' if cfg.shadows else 'false'}"/>
    <geom name="floor" type="plane" size="6 6 0.1" material="floor" contype="0" conaffinity="0"/>
    {mat_geom}
    {''.join(bodies)}
    <body name="rig" mocap="true">
      <camera name="cam" xyaxes="{right[0]} {right[1]} {right[2]} {up[0]} {up[1]} {up[2]}"
        resolution="{W} {H}" sensorsize="{W * 1e-5} {H * 1e-5}" focalpixel="{fx} {fy}"
        principalpixel="{0.5 * W - cx} {0.5 * H - cy}"/>
    </body>
  </worldbody>
</mujoco>"""


class BodyRenderer:
    """Offscreen MuJoCo renderer of the body primitives; use as a context manager (closes the GL
    context). ``render(t)`` draws frame t, ``render_all()`` every frame."""

    def __init__(self, joints, height: float, cam: CameraTrack, mat, cfg: RenderConfig = RenderConfig()):
        import mujoco
        os.environ.setdefault("MUJOCO_GL", "egl")
        self._mj = mujoco
        self.prim = body_primitives(joints, height)
        self.cam = cam
        self.model = mujoco.MjModel.from_xml_string(scene_xml(self.prim, cam, mat, cfg))
        self.data = mujoco.MjData(self.model)
        self._capsules = np.array([self.model.body(f"bone{k}").geomadr[0] for k in range(len(BONES))])
        self._rig = self.model.body("rig").mocapid[0]
        self._renderer = mujoco.Renderer(self.model, cam.height, cam.width)
        self.num_frames = self.prim.pos.shape[0]

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def _pose(self, t: int, hide_body: bool = False):
        d, m = self.data, self.model
        n = len(BONES) + 1
        d.mocap_pos[:n] = self.prim.pos[t] + (np.array([0.0, 0.0, -100.0]) if hide_body else 0.0)
        d.mocap_quat[:n] = self.prim.quat[t]
        m.geom_size[self._capsules, 1] = np.maximum(self.prim.half_length[t], 1e-4)
        d.mocap_pos[self._rig] = self.cam.position[t]
        self._mj.mj_kinematics(m, d)
        self._mj.mj_camlight(m, d)

    def render(self, t: int, hide_body: bool = False) -> np.ndarray:
        """Frame t as (H, W, 3) uint8 (``hide_body`` draws the empty scene from the same camera)."""
        self._pose(t, hide_body)
        self._renderer.update_scene(self.data, camera="cam")
        return self._renderer.render().copy()

    def render_all(self, progress=None) -> np.ndarray:
        frames = np.empty((self.num_frames, self.cam.height, self.cam.width, 3), dtype=np.uint8)
        for t in range(self.num_frames):   # one GL draw per frame (the renderer is not batched)
            frames[t] = self.render(t)
            if progress is not None:
                progress(t + 1)
        return frames
