"""pmx's per-frame image features: a deterministic, documented stand-in for MotionPRO's CLIFF features.

Real MotionPRO sequences carry 2048-d features from a frozen HRNet-W48 CLIFF backbone (256x192 person
crop, box scale 1.1, ImageNet normalisation). pmx cannot ship that network, so synthetic sequences
get features computed by this function, with the same shape, so FRAPPE++ trains on features exactly
as it would on real data. Layout of one frame's vector (D = ``dim``, default 2048):

``[0, D - 75)``   a fixed Gaussian random projection (seeded numpy PCG64, entries N(0, 1/n)) of the
                  person crop: the box (centre kept, enlarged to the 4:3 height:width aspect of a
                  256x192 crop, times 1.1) resampled bilinearly to 32 x 24 pixels (zero outside the
                  image), RGB in [0, 1] normalised with ImageNet's mean and std, flattened (n = 2304);
                  the frames already carry the occluders, so an occluded body part is not in the crop;
``[D - 75, D - 3)`` a 2D keypoint *detection* relative to the crop: for each of the 24 joints
                  ``(u - cx) / h``, ``(v - cy) / h`` (crop centre (cx, cy), crop height h) plus
                  Gaussian detector noise of ``keypoint_noise`` crop heights (default 0.025, about
                  6 px on a 256-px crop), for *visible* joints only -- an occluded joint, one outside
                  the image or behind the camera gets (0, 0) --, then the 24 visibility flags;
``[D - 3, D)``    CLIFF's box information ``[(cx - W/2) / f, (cy - H/2) / f, h / f]`` (f = fx).

What the features deliberately do *not* contain: no world-frame quantity (no 3D joints, no camera
pose, no translation, no depth of a joint); nothing about a joint hidden by an occluder. What a
monocular image gives is there and only that: the silhouette in the crop, noisy 2D joints of what
is visible, and the box (whose size and offset are CLIFF's only cue for distance and position).
A real CLIFF feature of an occluded frame is similarly blind to the hidden parts.

Same frames, boxes, keypoints, ``dim``, ``seed`` and ``keypoint_noise`` give bit-identical features on
any machine: the noise generator is seeded by ``seed`` and a SHA-256 digest of the keypoints.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache

import numpy as np

FEATURE_DIM = 2048
CROP_HW = (32, 24)
BOX_SCALE = 1.1
IMAGENET_MEAN = np.array([0.485, 0.456, 0.406])
IMAGENET_STD = np.array([0.229, 0.224, 0.225])
NUM_KEYPOINT_FEATURES = 24 * 3
NUM_BOX_FEATURES = 3
KEYPOINT_NOISE = 0.025              # detector noise, in crop heights


def crop_boxes(boxes) -> np.ndarray:
    """(T, 3) crop centre (cx, cy) and height h (pixels) from boxes (T, >=5) [i, x1, y1, x2, y2, ...]."""
    b = np.asarray(boxes, dtype=np.float64)
    cx, cy = 0.5 * (b[:, 1] + b[:, 3]), 0.5 * (b[:, 2] + b[:, 4])
    w, h = b[:, 3] - b[:, 1], b[:, 4] - b[:, 2]
    ratio = CROP_HW[0] / CROP_HW[1]
    hh = BOX_SCALE * np.maximum(np.maximum(h, w * ratio), 2.0)
    return np.stack([cx, cy, hh], axis=-1)


def person_crops(frames, boxes, out_hw=CROP_HW) -> np.ndarray:
    """(T, h, w, 3) float crops in [0, 1], bilinear, zero outside the image (no loop over frames)."""
    f = np.asarray(frames)
    T, H, W = f.shape[:3]
    c = crop_boxes(boxes)
    oh, ow = out_hw
    hh = c[:, 2]
    ww = hh * ow / oh
    # sample positions (pixel coordinates, centres at integer + 0.5)
    gy = (np.arange(oh) + 0.5) / oh - 0.5
    gx = (np.arange(ow) + 0.5) / ow - 0.5
    v = c[:, 1, None] + hh[:, None] * gy[None] - 0.5          # (T, oh), in index units
    u = c[:, 0, None] + ww[:, None] * gx[None] - 0.5          # (T, ow)
    v0, u0 = np.floor(v).astype(int), np.floor(u).astype(int)
    fv, fu = v - v0, u - u0
    t = np.arange(T)[:, None, None]

    def tap(vi, ui):
        ok = (vi[:, :, None] >= 0) & (vi[:, :, None] < H) & (ui[:, None, :] >= 0) & (ui[:, None, :] < W)
        px = f[t, np.clip(vi, 0, H - 1)[:, :, None], np.clip(ui, 0, W - 1)[:, None, :]] / 255.0
        return np.where(ok[..., None], px, 0.0)

    a, b = tap(v0, u0), tap(v0, u0 + 1)
    cc, d = tap(v0 + 1, u0), tap(v0 + 1, u0 + 1)
    wu, wv = fu[:, None, :, None], fv[:, :, None, None]
    return (a * (1 - wu) + b * wu) * (1 - wv) + (cc * (1 - wu) + d * wu) * wv


@lru_cache(maxsize=4)
def projection_matrix(n_in: int, n_out: int, seed: int) -> np.ndarray:
    """(n_in, n_out) float32 Gaussian projection, N(0, 1/n_in), from numpy's PCG64 with ``seed``."""
    rng = np.random.Generator(np.random.PCG64(seed))
    return rng.standard_normal((n_in, n_out), dtype=np.float32) / np.float32(np.sqrt(n_in))


def keypoint_detection(keypoints2d, crops, noise: float = KEYPOINT_NOISE, seed: int = 0) -> np.ndarray:
    """(T, 72) the keypoint block: crop-relative (u, v) of visible joints with detector noise
    (``noise`` crop heights, N(0, noise^2) per coordinate), zeros for hidden joints, then the flags.

    ``keypoints2d`` (T, 24, 3) [u, v, visible] pixels; ``crops`` (T, 3) from ``crop_boxes``."""
    kp = np.asarray(keypoints2d, dtype=np.float64)
    c = np.asarray(crops, dtype=np.float64)
    if not noise >= 0.0:
        raise ValueError(f"keypoint noise must be >= 0 crop heights, got {noise}")
    vis = kp[..., 2] > 0.5
    rel = (kp[..., :2] - c[:, None, :2]) / c[:, None, 2:3]
    if noise > 0.0:
        digest = int.from_bytes(hashlib.sha256(np.ascontiguousarray(kp).tobytes()).digest()[:8], "little")
        rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(seed), digest])))
        rel = rel + noise * rng.standard_normal(rel.shape)
    rel = np.where(vis[..., None], rel, 0.0)
    return np.concatenate([rel.reshape(len(kp), -1), vis.astype(np.float64)], axis=-1)


def image_features(frames, boxes, keypoints2d, K, dim: int = FEATURE_DIM, seed: int = 0,
                   keypoint_noise: float = KEYPOINT_NOISE) -> np.ndarray:
    """(T, dim) float32 features of frames (T, H, W, 3) uint8 with person boxes (T, >=5), 2D keypoints
    (T, 24, 3) [u, v, visible] and camera intrinsics K (3, 3); see the module docstring."""
    f = np.asarray(frames)
    if f.ndim != 4 or f.shape[-1] != 3:
        raise ValueError(f"frames have shape {f.shape}; expected (T, H, W, 3)")
    T, H, W = f.shape[:3]
    kp = np.asarray(keypoints2d, dtype=np.float64)
    b = np.asarray(boxes, dtype=np.float64)
    if kp.shape != (T, 24, 3) or b.ndim != 2 or b.shape[0] != T or b.shape[1] < 5:
        raise ValueError(f"keypoints {kp.shape} / boxes {b.shape} do not match {T} frames "
                         "(expected (T, 24, 3) and (T, >=5))")
    n_img = dim - NUM_KEYPOINT_FEATURES - NUM_BOX_FEATURES
    if n_img < 1:
        raise ValueError(f"feature dim {dim} is too small (at least {NUM_KEYPOINT_FEATURES + NUM_BOX_FEATURES + 1})")
    crops = (person_crops(f, b) - IMAGENET_MEAN) / IMAGENET_STD
    flat = crops.reshape(T, -1).astype(np.float32)
    img = flat @ projection_matrix(flat.shape[1], n_img, int(seed))
    c = crop_boxes(b)
    if not np.all(np.isfinite(kp[..., 2])):
        raise ValueError("keypoint visibility flags contain NaN")
    kfeat = keypoint_detection(kp, c, keypoint_noise, seed)
    fx = float(np.asarray(K)[0, 0])
    bfeat = np.stack([(c[:, 0] - 0.5 * W) / fx, (c[:, 1] - 0.5 * H) / fx, c[:, 2] / fx], axis=-1)
    return np.concatenate([img, kfeat.astype(np.float32), bfeat.astype(np.float32)], axis=-1)
