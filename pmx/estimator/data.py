"""Data pipeline of FRAPPE++ over MotionPRO-layout folders (real or pmx-synthetic).

A sequence becomes ``SequenceArrays`` (per-frame inputs and SMPL ground truth, numpy). Training
samples are *windows* of L frames with N neighbouring windows on each side: the model input covers
``C = (2N+1) L`` frames (indices clipped at the sequence's ends, ``valid`` False there); the targets
are the middle window's frames (``frame_valid`` False beyond the end). Windows start every
``DataConfig.stride`` frames for training and every L frames (non-overlapping, as in the paper) for
validation and inference.

Split (``split_by_subject``, ``split_within_subjects``): by subject -- the ``<subject>`` folder of
``root/<date>/<subject>/<motion>/`` -- the last ``val_fraction`` of the sorted subject names are the
held-out *test* subjects the tables report; of the remaining (training) subjects'
sequences, ``train_val_fraction`` per subject form the *validation* split that steers the
learning-rate schedule, the rest are trained on.

Normalisation (``Stats``, saved with the checkpoint as ``stats.npz``): image features are
standardised per dimension with the training frames' mean/std; translation and height are predicted
relative to the training mean/std (m).

Inputs kept compactly: pressure as 8-bit counts (``round(p * 255)``, exactly MotionPRO's storage),
converted to [0, 1] floats per batch.

Image input (``ModelConfig.image_input``): ``"features"`` reads the per-frame vectors
(``features.npy``); ``"crops"`` reads the RGB frames of ``color/`` and the person boxes of
``bbox.npy`` (``load_crops``): each frame is cut to a box of the model's crop aspect
(square for a square ``crop_size``) around the detection, enlarged by ``DataConfig.crop_scale``
(1.2, as CLIFF / WHAM crops) and clamped to the image (shrunk to fit, then shifted inside, so no
padding is invented), resampled (PIL, antialiased bilinear) to ``crop_size`` and kept as uint8
(T, H, W, 3); batches carry them as [0, 1] floats for the built-in CNN.

SPE input: for the ablations whose pressure branch is the Sparse Pressure Encoder (``full``,
``no_tcam``) a batch carries each frame's Hilbert-ordered point set ``{"points" (B, C, K, 3),
"mask" (B, C, K)}`` instead of the dense maps. The points are selected once per sequence
(``sequence_points``, numpy, bit-identical to SPE's in-graph selection) and cached on the
``SequenceArrays`` for the model's (max_points, threshold, Hilbert order, mat) -- so a batch is
about 25x smaller and the train step does no sorting. The convolutional pressure encoders
(``no_spe``, ``frappe_baseline``) get the dense maps (B, C, rows, cols).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pmx import safe_load
from pmx.body.kinematics import pose_to_mats
from pmx.body.smpl_tree import NUM_JOINTS
from pmx.data.motionpro import list_sequences, read_sequence, sequence_to_human
from pmx.estimator.config import Config, ModelConfig
from pmx.estimator.spe import points_of_maps


class DatasetError(ValueError):
    pass


@dataclass
class SequenceArrays:
    """One sequence, numpy. ``image`` (T, D) float32 features or (T, H, W, 3) uint8 crops;
    ``pressure`` (T, rows, cols) uint8 counts. Ground truth (None at inference): ``rotmats``
    (T, 24, 3, 3) local joint rotations (joint 0 = global_orient, z-up world), ``betas`` (T, 10),
    ``height`` (T,) m, ``transl`` (T, 3) m, ``joints`` (T, 24, 3) world m, ``contact`` (T, 24) bool.
    ``cam_axis`` (3,) unit viewing direction of the camera (world)."""

    name: str
    subject: str
    fps: float
    image: np.ndarray
    pressure: np.ndarray | None
    cam_axis: np.ndarray
    rotmats: np.ndarray | None = None
    betas: np.ndarray | None = None
    height: np.ndarray | None = None
    transl: np.ndarray | None = None
    joints: np.ndarray | None = None
    contact: np.ndarray | None = None
    folder: str = ""
    _points: tuple | None = dataclasses.field(default=None, repr=False, compare=False)

    @property
    def num_frames(self) -> int:
        return int(self.image.shape[0])

    def check(self) -> "SequenceArrays":
        T = self.num_frames
        where = self.folder or self.name
        arrays = {"pressure": self.pressure, "rotmats": self.rotmats, "betas": self.betas, "height": self.height,
                  "transl": self.transl, "joints": self.joints, "contact": self.contact}
        for key, a in arrays.items():
            if a is not None and a.shape[0] != T:
                raise DatasetError(f"{where}: {key} has {a.shape[0]} frames, the image stream has {T}")
            if a is not None and a.dtype.kind == "f" and not np.all(np.isfinite(a)):
                raise DatasetError(f"{where}: {key} contains NaN or inf")
        if self.image.dtype.kind == "f" and not np.all(np.isfinite(self.image)):
            raise DatasetError(f"{where}: image features contain NaN or inf")
        if T == 0:
            raise DatasetError(f"{where}: empty sequence")
        return self


def sequence_points(seq: SequenceArrays, m: ModelConfig) -> dict:
    """SPE's point set of every frame of ``seq`` (``spe.points_of_maps``): ``{"points" (T, K, 3),
    "mask" (T, K)}``, computed once and cached on the sequence for ``m``'s selection settings."""

    key = (m.max_points, m.pressure_threshold, m.hilbert_order, m.mat_rows, m.mat_cols)
    if seq._points is None or seq._points[0] != key:
        if seq.pressure is None:
            raise DatasetError(f"{seq.folder or seq.name}: no pressure maps, ablation {m.ablation!r} needs them")
        seq._points = (key, points_of_maps(seq.pressure.astype(np.float32) / 255.0, m))
    return seq._points[1]


def to_counts(pressure) -> np.ndarray:
    """[0, 1] floats -> uint8 counts (MotionPRO's 8-bit storage)."""
    p = np.asarray(pressure, dtype=np.float32)
    if p.size and (np.nanmin(p) < -1e-6 or np.nanmax(p) > 1.0 + 1e-6):
        raise DatasetError(f"pressure must be normalised to [0, 1], got range [{p.min():.3f}, {p.max():.3f}]")
    return np.clip(np.round(p * 255.0), 0, 255).astype(np.uint8)


def camera_axis(metadata: dict) -> np.ndarray:
    """Unit viewing direction of the camera in the world, from sequence metadata.

    Accepts ``camera.axis`` / ``camera.forward`` (3,), ``camera.R_world_to_camera`` (OpenCV
    extrinsics, row 2), or ``camera.R_world_from_cam`` /
    ``camera.rotation`` (3x3, camera z = optical axis, OpenCV convention), or camera position
    ``camera.position`` with ``camera.target``. Without camera metadata the axis is world +x
    (a camera in front of a subject facing it looks along -x; the orthographic term only needs the
    line, so the sign does not matter)."""
    cam = metadata.get("camera") if isinstance(metadata, dict) else None
    axis = None
    if isinstance(cam, dict):
        for key in ("axis", "forward", "optical_axis"):
            if key in cam:
                axis = np.asarray(cam[key], dtype=np.float64).reshape(3)
                break
        if axis is None and "R_world_to_camera" in cam:      # OpenCV x_cam = R x_world + t
            axis = np.asarray(cam["R_world_to_camera"], dtype=np.float64).reshape(3, 3)[2]
        if axis is None:
            for key in ("R_world_from_cam", "rotation", "R"):
                if key in cam:
                    axis = np.asarray(cam[key], dtype=np.float64).reshape(3, 3)[:, 2]
                    break
        if axis is None and "position" in cam and "target" in cam:
            axis = np.asarray(cam["target"], float).reshape(3) - np.asarray(cam["position"], float).reshape(3)
    if axis is None:
        axis = np.array([1.0, 0.0, 0.0])
    n = np.linalg.norm(axis)
    if not np.isfinite(n) or n < 1e-9:
        raise DatasetError(f"camera axis {axis} is degenerate")
    return (axis / n).astype(np.float32)


def subject_of(folder: str | Path) -> str:
    """``root/<date>/<subject>/<motion>`` -> ``<subject>``."""
    return Path(folder).parent.name


def crop_windows(bbox, image_hw, crop_hw, scale: float = 1.2) -> np.ndarray:
    """(T, 4) crop rectangles ``[x0, y0, x1, y1]`` (pixels, float) of person boxes.

    ``bbox`` (T, >=5) rows ``[i, x1, y1, x2, y2, ...]`` (``bbox.npy``); ``image_hw`` (H, W) of the
    frames; ``crop_hw`` (h, w) of the model's crops. The rectangle has the crop's aspect (a square for
    a square crop), is centred on the box, covers ``scale`` times the box's larger extent (at the
    crop aspect, at least 2 px), and is clamped to the image: shrunk to fit when larger than the
    image, then shifted so it lies inside it."""
    b = np.asarray(bbox, dtype=np.float64)
    H, W = (float(v) for v in image_hw)
    ch, cw = (float(v) for v in crop_hw)
    aspect = cw / ch                                                   # width / height of the crop
    cx, cy = 0.5 * (b[:, 1] + b[:, 3]), 0.5 * (b[:, 2] + b[:, 4])
    bw, bh = np.maximum(b[:, 3] - b[:, 1], 0.0), np.maximum(b[:, 4] - b[:, 2], 0.0)
    h = np.maximum(scale * np.maximum(bh, bw / aspect), 2.0)
    h = np.minimum(h, min(H, W / aspect))                              # shrink to fit the image
    w = h * aspect
    x0 = np.clip(cx - 0.5 * w, 0.0, W - w)                             # shift inside
    y0 = np.clip(cy - 0.5 * h, 0.0, H - h)
    return np.stack([x0, y0, x0 + w, y0 + h], axis=-1)


def load_crops(folder, rgb_paths, bbox, crop_hw, scale: float = 1.2) -> np.ndarray:
    """(T, h, w, 3) uint8 person crops of a sequence's ``color/`` frames (see ``crop_windows``).

    Raises ``DatasetError`` naming the folder when the frames or the boxes are missing, unreadable or
    of a different count."""
    from PIL import Image

    folder = Path(folder)
    if not rgb_paths:
        raise DatasetError(f"{folder / 'color'}: no RGB frames (color/*.png|jpg); "
                           f"FRAPPE++ with image_input='crops' needs them")
    if bbox is None:
        raise DatasetError(f"{folder / 'bbox.npy'}: missing; FRAPPE++ with image_input='crops' needs the "
                           f"person boxes (rows [i, x1, y1, x2, y2, score])")
    if len(bbox) != len(rgb_paths):
        raise DatasetError(f"{folder}: {len(rgb_paths)} frames in color/ but {len(bbox)} boxes in bbox.npy")
    ch, cw = (int(v) for v in crop_hw)
    out = np.empty((len(rgb_paths), ch, cw, 3), np.uint8)
    size = None
    for t, path in enumerate(rgb_paths):
        try:
            with Image.open(path) as im:
                img = im.convert("RGB")
        except Exception as e:  # unreadable or truncated image
            raise DatasetError(f"{path}: cannot be read as an image ({e})") from e
        if size is None:
            size = img.size
            rect = crop_windows(bbox, (size[1], size[0]), (ch, cw), scale)
        elif img.size != size:
            raise DatasetError(f"{path}: {img.size[0]}x{img.size[1]} pixels, the first frame of "
                               f"{folder / 'color'} has {size[0]}x{size[1]}")
        out[t] = np.asarray(img.resize((cw, ch), Image.Resampling.BILINEAR, box=tuple(rect[t])))
    return out


def from_sequence(seq, human, name: str, m: ModelConfig | None = None, crop_scale: float = 1.2) -> SequenceArrays:
    """``SequenceArrays`` from a ``pmx.data.motionpro.MotionProSequence`` and its ``HumanMotion``
    ground truth (``sequence_to_human``; None at inference). The image stream is what ``m`` asks
    for (``m.image_input``; features when ``m`` is None): the per-frame features, or person crops
    of ``color/`` (``load_crops``, ``crop_scale`` the box enlargement)."""
    folder = str(getattr(seq, "folder", name))
    if m is not None and m.image_input == "crops":
        image = load_crops(folder, list(getattr(seq, "rgb_paths", []) or []), getattr(seq, "bbox", None),
                           m.crop_size, crop_scale)
    else:
        if seq.features is None:
            raise DatasetError(f"{folder}: no per-frame image features (features.npy or the name in meta.json); "
                               f"FRAPPE++ with image_input='features' needs them")
        image = np.asarray(seq.features, dtype=np.float32)
    meta = dict(getattr(seq, "metadata", {}) or {})
    cam_file = Path(folder) / "camera.npz"             # pmx synth: per-frame OpenCV extrinsics
    if "camera" not in meta and cam_file.is_file():
        z = safe_load.read_npz(cam_file)
        if "R" in z:
            meta["camera"] = {"axis": np.asarray(z["R"]).reshape(-1, 3, 3)[:, 2].mean(axis=0)}
    out = SequenceArrays(name=name, subject=subject_of(folder), fps=float(seq.fps), image=image,
                         pressure=to_counts(seq.pressure) if seq.pressure is not None else None,
                         cam_axis=camera_axis(meta), folder=folder)
    if human is not None:
        T = human.num_frames
        out.rotmats = np.asarray(pose_to_mats(np.asarray(human.global_orient), np.asarray(human.body_pose)),
                                 dtype=np.float32)
        out.betas = np.broadcast_to(np.asarray(human.betas, np.float32)[:10], (T, 10)).copy()
        out.height = np.full((T,), float(human.height), np.float32)
        out.transl = np.asarray(human.transl, np.float32)
        out.joints = np.asarray(human.joints, np.float32)
        c = human.contact
        out.contact = np.zeros((T, NUM_JOINTS), bool) if c is None else np.asarray(c, bool)
    return out.check()


def load_folder(folder, cfg: Config, body_model=None, with_targets: bool = True) -> SequenceArrays:
    """Read one MotionPRO-layout sequence folder (A's reader) into ``SequenceArrays``."""

    seq = read_sequence(folder, fps=cfg.data.fps, features_name=cfg.data.features_name)
    # without a model file, sequence_to_human builds the built-in skeleton at the subject's height
    human = sequence_to_human(seq, body_model) if with_targets else None
    return from_sequence(seq, human, name=str(folder), m=cfg.model, crop_scale=cfg.data.crop_scale)


def load_dataset(root, cfg: Config, body_model=None, progress: bool = True) -> list[SequenceArrays]:
    """All sequences under ``root`` (``list_sequences``), with ground truth."""

    root = Path(root)
    if not root.exists():
        raise DatasetError(f"{root}: no such data folder")
    folders = list_sequences(root)
    if not folders:
        raise DatasetError(f"{root}: no MotionPRO-layout sequence (a folder with pressure.npz) found")
    out = []
    for i, f in enumerate(folders):
        s = load_folder(f, cfg, body_model)
        s.name = str(Path(f).relative_to(root)) if Path(f).is_relative_to(root) else str(f)
        if progress:
            print(f"[pmx.estimator] loaded {i + 1}/{len(folders)} {s.name}: {s.num_frames} frames", flush=True)
        out.append(s)
    check_compatible(out, cfg.model)
    return out


def check_compatible(seqs: list[SequenceArrays], m: ModelConfig) -> None:
    for s in seqs:
        if m.image_input == "features" and (s.image.ndim != 2 or s.image.shape[1] != m.feature_dim):
            raise DatasetError(f"{s.folder or s.name}: image features are {s.image.shape[1:]}, the config "
                               f"expects ({m.feature_dim},) (ModelConfig.feature_dim)")
        want = tuple(m.crop_size) + (3,)
        if m.image_input == "crops" and (s.image.ndim != 4 or s.image.shape[1:] != want or s.image.dtype != np.uint8):
            raise DatasetError(f"{s.folder or s.name}: image stream is {s.image.dtype} {s.image.shape[1:]}, the config "
                               f"expects uint8 crops {want} (ModelConfig.crop_size; image_input='crops')")
        if m.uses_pressure:
            if s.pressure is None:
                raise DatasetError(f"{s.folder or s.name}: no pressure maps, ablation {m.ablation!r} needs them")
            if s.pressure.shape[1:] != (m.mat_rows, m.mat_cols):
                raise DatasetError(f"{s.folder or s.name}: pressure maps are {s.pressure.shape[1:]}, the config "
                                   f"expects {(m.mat_rows, m.mat_cols)}")


def split_by_subject(seqs: list[SequenceArrays], val_fraction: float):
    """(train, val) lists; the last ``val_fraction`` of sorted subjects (>= 1 with >= 2 subjects)."""
    subjects = sorted({s.subject for s in seqs})
    if len(subjects) < 2 or val_fraction <= 0:
        return list(seqs), []
    n_val = min(len(subjects) - 1, max(1, int(round(val_fraction * len(subjects)))))
    val_subjects = set(subjects[-n_val:])
    return [s for s in seqs if s.subject not in val_subjects], [s for s in seqs if s.subject in val_subjects]


def split_within_subjects(seqs: list[SequenceArrays], fraction: float):
    """(fit, val) lists: ``fraction`` of each subject's sequences held out, for a validation split of
    the training subjects (what steers the learning-rate schedule; the held-out subject of
    ``split_by_subject`` stays untouched).

    Deterministic: subject i (sorted names, i = 0, 1, ...) with n sequences holds out
    h = floor(fraction * n + 1/2) of them, at the positions (o + r) mod n, r < h, of its sequences
    sorted by name, where o is the number held out by the subjects before it. With every subject
    recording the same motions this holds out a different motion for each subject, so every motion
    still occurs in ``fit``. A subject with h = 0 (fewer than 1 / (2 fraction) sequences) keeps all
    of them; every subject keeps at least one."""
    if not 0.0 <= fraction < 1.0:
        raise ValueError(f"train-subject validation fraction must be in [0, 1), got {fraction}")
    held, offset = set(), 0
    for subject in sorted({s.subject for s in seqs}):
        names = sorted(s.name for s in seqs if s.subject == subject)
        n = len(names)
        h = min(n - 1, int(np.floor(fraction * n + 0.5)))
        held.update(names[(offset + r) % n] for r in range(h))
        offset += h
    return [s for s in seqs if s.name not in held], [s for s in seqs if s.name in held]


# ---------------------------------------------------------------------------------------------
# normalisation statistics


def compute_stats(seqs: list[SequenceArrays]) -> dict:
    """Training-set statistics (float32 numpy): feat_mean/std (D,), transl_mean/std (3,),
    height_mean/std (scalars; std floors 0.05 m for height, 0.05 m for translation)."""
    if not seqs:
        raise DatasetError("no training sequence to compute normalisation statistics from")
    stats = {}
    if seqs[0].image.ndim == 2:
        feats = np.concatenate([s.image for s in seqs], axis=0).astype(np.float64)
        stats["feat_mean"] = feats.mean(axis=0)
        stats["feat_std"] = np.maximum(feats.std(axis=0), 1e-6)
    else:
        stats["feat_mean"] = np.zeros((1,))
        stats["feat_std"] = np.ones((1,))
    if seqs[0].transl is not None:
        tr = np.concatenate([s.transl for s in seqs], axis=0)
        h = np.concatenate([s.height for s in seqs], axis=0)
        stats["transl_mean"], stats["transl_std"] = tr.mean(axis=0), np.maximum(tr.std(axis=0), 0.05)
        stats["height_mean"], stats["height_std"] = np.asarray(h.mean()), np.asarray(max(h.std(), 0.05))
    return {k: np.asarray(v, np.float32) for k, v in stats.items()}


def save_stats(stats: dict, path) -> None:
    np.savez(path, **stats)


def load_stats(path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: normalisation statistics missing (written by training next to the checkpoint)")
    stats = {k: np.asarray(v, np.float32) for k, v in safe_load.read_npz(path).items()}
    need = ("feat_mean", "feat_std", "transl_mean", "transl_std", "height_mean", "height_std")
    missing = [k for k in need if k not in stats]
    if missing:
        raise DatasetError(f"{path}: statistics lack {missing}")
    return stats


# ---------------------------------------------------------------------------------------------
# windows and batches


@dataclass(frozen=True)
class Windows:
    """Window table: ``seq`` (W,) sequence index, ``start`` (W,) first frame of the middle window."""

    seq: np.ndarray
    start: np.ndarray

    def __len__(self) -> int:
        return int(self.seq.shape[0])

    def take(self, idx) -> "Windows":
        return Windows(self.seq[idx], self.start[idx])


def make_windows(lengths, window: int, stride: int) -> Windows:
    """Windows starting at 0, stride, ... while the window starts inside the sequence."""
    seq, start = [], []
    for i, T in enumerate(lengths):
        s = np.arange(0, int(T), int(stride))
        if stride != window:          # overlapping training windows: keep full ones (plus the first)
            s = s[(s + window <= T) | (s == 0)]
        seq.append(np.full(s.shape, i))
        start.append(s)
    return Windows(np.concatenate(seq).astype(np.int64), np.concatenate(start).astype(np.int64))


def context_indices(start, length, window: int, neighbours: int):
    """Frame indices (n, C) of the extended windows and their validity, C = (2N+1) L."""
    offs = np.arange(-neighbours * window, (neighbours + 1) * window)
    f = np.asarray(start)[:, None] + offs[None, :]
    length = np.asarray(length)[:, None]
    valid = (f >= 0) & (f < length)
    return np.clip(f, 0, length - 1), valid


def normalise_image(image, stats, m: ModelConfig):
    if m.image_input == "features":
        return (np.asarray(image, np.float32) - stats["feat_mean"]) / stats["feat_std"]
    return np.asarray(image, np.float32) / 255.0


def make_batch(seqs: list[SequenceArrays], win: Windows, stats: dict, m: ModelConfig,
               with_targets: bool = True) -> dict:
    """Numpy batch of windows ``win``: inputs ``image`` (B, C, ...), ``pressure`` -- SPE's point sets
    ``{"points" (B, C, K, 3), "mask" (B, C, K)}`` when ``m.uses_spe``, else maps (B, C, rows, cols)
    float32 in [0, 1] (absent without pressure) --, ``valid`` (B, C); targets over the middle window
    (B, L, ...) and ``frame_valid`` (B, L) float32."""
    L, N = m.window, m.neighbours
    lengths = np.array([seqs[i].num_frames for i in win.seq])
    idx, valid = context_indices(win.start, lengths, L, N)
    mid = slice(N * L, (N + 1) * L)
    image = np.stack([seqs[s].image[i] for s, i in zip(win.seq, idx)])
    batch = {"image": normalise_image(image, stats, m), "valid": valid}
    if m.uses_spe:
        pts = [sequence_points(seqs[s], m) for s in win.seq]
        batch["pressure"] = {"points": np.stack([p["points"][i] for p, i in zip(pts, idx)]),
                             "mask": np.stack([p["mask"][i] for p, i in zip(pts, idx)])}
    elif m.uses_pressure:
        batch["pressure"] = np.stack([seqs[s].pressure[i] for s, i in zip(win.seq, idx)]).astype(np.float32) / 255.0
    batch["frame_valid"] = valid[:, mid].astype(np.float32)
    batch["cam_axis"] = np.stack([seqs[s].cam_axis for s in win.seq]).astype(np.float32)
    if with_targets:
        t_idx = idx[:, mid]
        for key in ("rotmats", "betas", "height", "transl", "joints", "contact"):
            batch[key] = np.stack([getattr(seqs[s], key)[i] for s, i in zip(win.seq, t_idx)])
    return batch


def pad_windows(win: Windows, multiple: int) -> tuple[Windows, int]:
    """Repeat the last window so the count is a multiple of ``multiple``; returns (windows, n_real)."""
    n = len(win)
    pad = (-n) % multiple
    if pad == 0:
        return win, n
    idx = np.concatenate([np.arange(n), np.full(pad, n - 1)])
    return win.take(idx), n


def iterate_batches(seqs, win: Windows, stats, m: ModelConfig, batch_size: int, epoch_seed: int | None):
    """Fixed-shape batches (so the train step compiles once). With ``epoch_seed`` the windows are
    shuffled by ``np.random.default_rng(epoch_seed)`` and the remainder dropped (a dataset smaller
    than one batch is sampled with repetition to one full batch); without, all windows in order,
    the last batch padded, ``frame_valid`` zero on the padding."""
    n = len(win)
    if epoch_seed is not None:
        rng = np.random.default_rng(epoch_seed)
        order = rng.permutation(n) if n >= batch_size else rng.integers(0, n, batch_size)
        for b in range(max(1, len(order) // batch_size)):
            yield make_batch(seqs, win.take(order[b * batch_size:(b + 1) * batch_size]), stats, m)
        return
    padded, n_real = pad_windows(win, batch_size)
    for b in range(len(padded) // batch_size):
        sl = slice(b * batch_size, (b + 1) * batch_size)
        batch = make_batch(seqs, padded.take(np.arange(len(padded))[sl]), stats, m)
        real = np.arange(len(padded))[sl] < n_real
        batch["frame_valid"] = batch["frame_valid"] * real[:, None]
        yield batch


def replace(seq: SequenceArrays, **kw) -> SequenceArrays:
    return dataclasses.replace(seq, **kw)
