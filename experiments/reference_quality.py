"""How far each estimated reference is from the ground truth's, per motion, before any policy runs:
the robot reference (retargeted) of a source against the ground-truth robot reference of the same
clip, and its pressure offset o_ref and contact labels against the ground truth's. Table 5's
``c.compare`` unit writes it (``OUT/motions/compare/references.{json,md}``); it is what explains a
policy's error against the ground truth that its own-reference error does not show.

Columns (``pmx.eval.metrics`` definitions; all on the G1 reference, 50 fps):
``WMPJPE`` (m, world frame, first-frame aligned), ``RPE`` (m, root), ``MJAE`` (rad),
``o_ref MAE`` (mean |o_src - o_gt|; o in [0, 1] on the ground, 2 airborne: ``pmx.pressure``), ``contact acc`` (frames on which both feet's
labels equal the ground truth's, FCA's rule), ``jitter`` (m/s^3 of the body positions) and
``foot slide`` (m/s, the retargeting report's ``foot_sliding_mps``; the ground truth's too).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pmx.eval import metrics
from pmx.motion import load_motion

COLUMNS = ("WMPJPE", "RPE", "MJAE", "o_ref MAE", "contact acc", "jitter", "foot slide")


def clip_row(src, gt, report: dict | None) -> dict:
    """One source clip against its ground-truth clip (both ``Motion``; the same frame count)."""
    if src.num_frames != gt.num_frames:
        raise ValueError(f"the source has {src.num_frames} frames, the ground truth {gt.num_frames}")
    return {
        "WMPJPE": metrics.wmpjpe(src.body_pos_w, gt.body_pos_w),
        "RPE": metrics.root_position_error(src.body_pos_w[:, 0], gt.body_pos_w[:, 0]),
        "MJAE": metrics.mjae(src.joint_pos, gt.joint_pos),
        "o_ref MAE": float(np.mean(np.abs(src.pressure_offset - gt.pressure_offset))),
        "contact acc": metrics.foot_contact_accuracy(src.foot_contact, gt.foot_contact),
        "jitter": metrics.jitter(src.body_pos_w, src.fps),
        "foot slide": None if report is None else report.get("foot_sliding_mps"),
    }


def compare(motions: Path, sources: list[str], gt: str = "gt") -> dict:
    """``motions/<source>/<clip>.npz`` (and ``motions/report_<source>/<clip>.json``) -> per source, per
    clip rows and their mean over clips (clips of one length, so the plain mean is duration-weighted)."""
    motions = Path(motions)
    clips = sorted(p.stem for p in (motions / gt).glob("*.npz"))
    if not clips:
        raise FileNotFoundError(f"{motions / gt}: no ground-truth clips (*.npz)")
    out = {"columns": list(COLUMNS), "clips": clips, "sources": {}}
    for source in [gt, *sources]:
        rows = {}
        for clip in clips:
            path = motions / source / f"{clip}.npz"
            if not path.is_file():
                raise FileNotFoundError(f"{path}: the source {source!r} has no clip {clip!r} (the ground truth has)")
            rep_path = motions / f"report_{source}" / f"{clip}.json"
            report = json.loads(rep_path.read_text()) if rep_path.is_file() else None
            try:
                rows[clip] = clip_row(load_motion(path), load_motion(motions / gt / f"{clip}.npz"), report)
            except ValueError as e:
                raise ValueError(f"{path}: {e}") from None
        mean = {c: (None if any(r[c] is None for r in rows.values()) else float(np.mean([r[c] for r in rows.values()])))
                for c in COLUMNS}
        out["sources"][source] = {"clips": rows, "mean": mean}
    return out


def _fmt(v) -> str:
    return "n/a" if v is None else f"{v:.3f}"


def markdown(result: dict, labels: dict[str, str]) -> str:
    cols = result["columns"]
    lines = ["| reference | clip | " + " | ".join(cols) + " |", "| --- | --- | " + " | ".join("---:" for _ in cols) + " |"]
    for source, res in result["sources"].items():
        name = labels.get(source, source)
        lines.append(f"| {name} | **mean** | " + " | ".join(_fmt(res["mean"][c]) for c in cols) + " |")
        for clip, row in res["clips"].items():
            lines.append(f"| {name} | {clip} | " + " | ".join(_fmt(row[c]) for c in cols) + " |")
    return "\n".join(lines) + "\n"
