"""``python -m pmx.eval mocap``: motion-capture metrics of estimated human motion against ground truth,
in the paper's units and table layout (MotionPRO tables: pose, global trajectory, ablation).

    python -m pmx.eval mocap --pred OUT.npz --gt SEQ_DIR [--body-model SMPL_NEUTRAL.pkl]
    python -m pmx.eval mocap --pred runs/full/pred --label full --pred runs/nop/pred --label "w/o Pressure" \\
        --gt data/synth_default [--table all|pose|trajectory|ablation] [--convention peers|paper] [--json m.json]

``--pred`` is a pmx human npz (``pmx.estimator infer`` writes one) or a folder of them; ``--gt`` a
sequence (MotionPRO-layout folder, pmx/AMASS npz, BVH: anything ``pmx.data.load.load_human`` reads)
or a root folder: prediction ``PRED/<rel>.npz`` is matched with ground truth ``GT/<rel>``. Several
``--pred`` give several table rows (``--label`` names them, in order).

Definitions (``pmx.eval.metrics``; positions are world joints, z up): MPJPE (root-relative, 24 joints),
PMPJPE (per-frame Procrustes), PVE (root-relative mesh vertices: with ``--body-model FILE``, an SMPL
``.pkl``/``.npz``, both the prediction's and the ground truth's parameters go through the model's
linear blend skinning, each with its own betas, and each mesh is taken relative to its own LBS pelvis,
as WHAM/GVHMR do; without a model file the column is n/a and a line under the table says why),
Accel (second-difference error, root-relative), WMPJPE / WAMPJPE (100-frame chunks, similarity fit on
the first two / all frames), RTE (rigid alignment of the whole root trajectory), Jitter (third
difference of the predicted joints x fps^3), WBCE (height of the predicted joints that the ground
truth labels in contact), GTraj (global root error), GMPJPE (global joints), LPM (PMPJPE of the lower
body), FS (displacement of predicted ankle/foot joints between consecutive ground-truth contact
frames). Sequences are combined weighted by their frame counts.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import tyro

from pmx.body.model import BodyModel
from pmx.body.smpl_tree import LEFT_FOOT_JOINTS, LOWER_BODY_JOINTS, RIGHT_FOOT_JOINTS
from pmx.data.load import load_human
from pmx.eval import metrics as M

FOOT_JOINTS = tuple(LEFT_FOOT_JOINTS) + tuple(RIGHT_FOOT_JOINTS)
ALL_METRICS = ("MPJPE", "PMPJPE", "PVE", "Accel", "WMPJPE", "WAMPJPE", "RTE", "Jitter", "WBCE",
               "GTraj", "GMPJPE", "LPM", "FS")
TABLES = {
    "pose": ("MPJPE", "PMPJPE", "PVE", "Accel"),
    "trajectory": ("WMPJPE", "WAMPJPE", "RTE", "Jitter", "WBCE"),
    "ablation": ("MPJPE", "PMPJPE", "LPM", "GTraj", "GMPJPE", "Jitter", "Accel", "FS"),
}
TABLE_TITLES = {"pose": "Evaluation of global pose estimation", "trajectory": "Evaluation of global trajectory",
                "ablation": "Ablation study"}


class MocapEvalError(ValueError):
    pass


def sequence_metrics(pred_joints, gt_joints, gt_contact, fps: float, pred_verts=None, gt_verts=None) -> dict:
    """All mocap metrics (SI units: m, m/frame^2, m/s^3) of one sequence.

    Args:
      pred_joints, gt_joints: (T, 24, 3) world joints (m, z up).
      gt_contact: (T, 24) bool ground-truth contact labels, or None (WBCE, FS are then nan).
      fps: frame rate (Jitter).
      pred_verts, gt_verts: optional (T, V, 3) mesh vertices (PVE), nan otherwise.
    """
    p, g = np.asarray(pred_joints, np.float64), np.asarray(gt_joints, np.float64)
    if p.shape != g.shape or p.ndim != 3 or p.shape[-1] != 3:
        raise MocapEvalError(f"prediction joints {p.shape} and ground truth {g.shape} must both be (T, J, 3)")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(g))):
        raise MocapEvalError("joints contain NaN or inf")
    out = {
        "MPJPE": M.mpjpe(p, g), "PMPJPE": M.pmpjpe(p, g),
        "Accel": M.accel_error(p, g) if len(p) >= 3 else math.nan,
        "WMPJPE": M.wmpjpe_chunks(p, g), "WAMPJPE": M.wampjpe(p, g),
        "RTE": M.rte(p[:, 0], g[:, 0]),
        "Jitter": M.jitter(p, fps) if len(p) >= 4 else math.nan,
        "GTraj": M.gtraj(p[:, 0], g[:, 0]), "GMPJPE": M.gmpjpe(p, g),
        "LPM": M.lpm(p, g, LOWER_BODY_JOINTS),
        "PVE": math.nan, "WBCE": math.nan, "FS": math.nan,
    }
    if pred_verts is not None and gt_verts is not None:
        out["PVE"] = M.pve(pred_verts, gt_verts, p[:, 0], g[:, 0])
    if gt_contact is not None:
        c = np.asarray(gt_contact, bool)
        if c.shape != p.shape[:2]:
            raise MocapEvalError(f"contact labels {c.shape} do not match joints {p.shape[:2]}")
        out["WBCE"] = M.wbce(p, c)
        idx = list(FOOT_JOINTS)
        out["FS"] = M.foot_sliding(p[:, idx], c[:, idx])
    return out


def aggregate_rows(rows: list[dict], weights) -> dict:
    """Frame-weighted mean of per-sequence metric dicts (nan entries are skipped)."""
    out = {}
    w = np.asarray(weights, np.float64)
    for k in ALL_METRICS:
        v = np.array([r.get(k, math.nan) for r in rows], np.float64)
        ok = np.isfinite(v)
        out[k] = float(np.sum(v[ok] * w[ok]) / np.sum(w[ok])) if ok.any() else math.nan
    return out


def to_paper(row: dict, convention: str = M.DEFAULT_UNIT_CONVENTION) -> dict:
    return {k: M.to_paper_units(k, v, convention) for k, v in row.items() if k in ALL_METRICS}


def format_cell(value) -> str:
    """A table cell: one decimal as in the paper's tables, but two significant digits between 1e-4
    and 1, so a small value (an Accel in m/frame^2) does not print as 0.0; below 1e-4 (rounding noise
    of a zero error in mm) 0.0; n/a for a missing value."""
    if value is None or not np.isfinite(value):
        return "n/a"
    v = float(value)
    if abs(v) < 1e-4 or abs(v) >= 1.0:
        return f"{v:.1f}"
    return f"{v:.{1 - int(math.floor(math.log10(abs(v))))}f}"


def format_table(rows: dict[str, dict], table: str, convention: str = M.DEFAULT_UNIT_CONVENTION) -> str:
    """Markdown table of SI rows ``{label: metrics}`` converted to the paper's units."""
    cols = TABLES[table]
    unit = M.UNIT_LABELS[convention]
    lines = [f"{TABLE_TITLES[table]} ({unit}, others mm)", "",
             "| Method | " + " | ".join(cols) + " |", "|---|" + "---|" * len(cols)]
    for label, row in rows.items():
        pr = to_paper(row, convention)
        cells = [format_cell(pr[c]) for c in cols]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    notes = {}  # note -> labels whose n/a column it explains
    for label, row in rows.items():
        for k, note in (row.get("notes") or {}).items():
            if k in cols and not np.isfinite(row.get(k, math.nan)):
                notes.setdefault(f"{k} n/a: {note}", []).append(label)
    for note, labels in notes.items():
        lines.append("")
        lines.append(note + ("" if len(labels) == len(rows) else f" ({', '.join(labels)})"))
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# files


def _load(path, fps=None):
    try:
        return load_human(path, fps=fps)
    except (FileNotFoundError, KeyError, ValueError) as e:
        raise MocapEvalError(f"{path}: cannot read ({e})") from e


PVE_NO_MODEL = ("no --body-model FILE given: PVE needs SMPL mesh vertices (pass the SMPL model file, "
                "SMPL_NEUTRAL.pkl or .npz, that the motions' betas belong to)")


def mesh_pve(body, pred, gt, chunk: int = 256) -> float:
    """PVE (m) of two HumanMotions through ``body``'s LBS: mean vertex distance after subtracting each
    mesh's own pelvis (joint 0 of the same LBS), in frame chunks of ``chunk`` (6890 vertices a frame)."""
    total, n = 0.0, 0
    for a in range(0, pred.num_frames, chunk):
        b = min(a + chunk, pred.num_frames)
        pp = body.forward(pred.global_orient[a:b], pred.body_pose[a:b], pred.transl[a:b], pred.betas)
        pg = body.forward(gt.global_orient[a:b], gt.body_pose[a:b], gt.transl[a:b], gt.betas)
        total += M.pve(pp.vertices, pg.vertices, pp.joints[:, 0], pg.joints[:, 0]) * (b - a)
        n += b - a
    return total / n


def pair_metrics(pred_path, gt_path, body=None) -> tuple[dict, int]:
    """Metrics of one prediction file against its ground truth; PVE through ``body`` (a mesh
    ``BodyModel``) when given, else nan with ``row["notes"]["PVE"]`` saying why."""
    pred, gt = _load(pred_path), _load(gt_path)
    if abs(float(pred.fps) - float(gt.fps)) > 1e-3:
        raise MocapEvalError(f"{pred_path}: {pred.fps} fps, ground truth {gt_path} has {gt.fps} fps")
    if pred.num_frames != gt.num_frames:
        raise MocapEvalError(f"{pred_path}: {pred.num_frames} frames, ground truth {gt_path} has {gt.num_frames}")
    contact = gt.contact if gt.contact_source != "none" else None
    row = sequence_metrics(pred.joints, gt.joints, contact, gt.fps)
    if body is not None and body.has_mesh:
        try:
            row["PVE"] = mesh_pve(body, pred, gt)
        except ValueError as e:
            raise MocapEvalError(f"{pred_path} / {gt_path}: PVE through {body.name}: {e}") from e
    else:
        row["notes"] = {"PVE": PVE_NO_MODEL if body is None else f"{body.name} has no mesh"}
    return row, pred.num_frames


def collect_pairs(pred, gt) -> list[tuple[Path, Path]]:
    pred, gt = Path(pred), Path(gt)
    if not pred.exists():
        raise MocapEvalError(f"{pred}: no such prediction file or folder")
    if not gt.exists():
        raise MocapEvalError(f"{gt}: no such ground-truth file or folder")
    if pred.is_file():
        return [(pred, gt)]
    pairs = []
    for f in sorted(pred.rglob("*.npz")):
        rel = f.relative_to(pred).with_suffix("")
        cand = [gt / rel, gt / (str(rel) + ".npz")]
        match = next((c for c in cand if c.exists()), None)
        if match is None:
            raise MocapEvalError(f"{f}: no ground truth {cand[0]} for this prediction")
        pairs.append((f, match))
    if not pairs:
        raise MocapEvalError(f"{pred}: no .npz predictions inside")
    return pairs


def evaluate(pred, gt, body=None) -> dict:
    """Frame-weighted metrics of every prediction under ``pred`` against ``gt``; ``notes`` (metric ->
    why it is n/a) when a metric could not be computed for some sequence."""
    rows, weights = [], []
    for p, g in collect_pairs(pred, gt):
        r, n = pair_metrics(p, g, body)
        rows.append(r)
        weights.append(n)
    agg = aggregate_rows(rows, weights)
    agg["n_sequences"], agg["n_frames"] = len(rows), int(sum(weights))
    notes = {k: v for r in rows for k, v in r.get("notes", {}).items()}
    if notes:
        agg["notes"] = notes
    return agg


@dataclasses.dataclass(frozen=True)
class MocapArgs:
    """motion-capture metrics of estimated motion against ground truth (MPJPE, WMPJPE, FS, ...)"""
    pred: Annotated[tyro.conf.UseAppendAction[tuple[str, ...]], tyro.conf.arg(metavar="PRED")]
    """prediction npz or folder (repeat for rows)"""
    gt: str
    """ground-truth sequence or root folder"""
    label: Annotated[tyro.conf.UseAppendAction[tuple[str, ...]], tyro.conf.arg(metavar="LABEL")] = ()
    """row label for each --pred, in order (default: the file names)"""
    table: Literal[("all", *TABLES)] = "all"
    """which of the paper's tables"""
    convention: M.UnitConvention = M.DEFAULT_UNIT_CONVENTION
    """units of Accel/Jitter: peers (WHAM/GVHMR's mm/frame^2, 10 m/s^3, the paper's magnitudes) or paper"""
    body_model: Annotated[str | None, tyro.conf.arg(metavar="FILE")] = None
    """SMPL model file (.pkl/.npz) for PVE: both motions' parameters skinned with it (without one PVE is n/a)"""
    json: str | None = None
    """write SI and paper-unit values here"""


PROG = "python -m pmx.eval mocap"


def parse(argv=None) -> MocapArgs:
    """The options of ``argv``; a bad value or no ``--pred``: a message naming the flag, SystemExit(2)."""
    args = tyro.cli(MocapArgs, args=argv, prog=PROG, description=__doc__)
    if not args.pred:
        print(f"{PROG}: error: the following arguments are required: --pred", file=sys.stderr)
        raise SystemExit(2)
    return args


def run(args) -> int:
    labels = list(args.label or [])
    if labels and len(labels) != len(args.pred):
        print(f"error: {len(labels)} --label for {len(args.pred)} --pred", file=sys.stderr)
        return 2
    labels = labels or [Path(p).stem for p in args.pred]
    body = None
    if args.body_model:
        try:
            body = BodyModel.from_file(args.body_model)
        except (FileNotFoundError, ValueError) as e:
            print(f"error: --body-model: {e}", file=sys.stderr)
            return 2
    rows = {}
    try:
        for label, pred in zip(labels, args.pred):
            rows[label] = evaluate(pred, args.gt, body)
            print(f"[pmx.eval] {label}: {rows[label]['n_sequences']} sequences, {rows[label]['n_frames']} frames",
                  flush=True)
    except MocapEvalError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    tables = TABLES if args.table == "all" else {args.table: TABLES[args.table]}
    for t in tables:
        print("\n" + format_table(rows, t, args.convention))
    if args.json:
        Path(args.json).write_text(json.dumps(
            {lab: {"si": {k: v for k, v in r.items() if k != "notes"}, "paper_units": to_paper(r, args.convention),
                   "convention": args.convention, "units": M.UNIT_LABELS[args.convention] + ", others mm",
                   "notes": r.get("notes", {}), "body_model": None if body is None else body.name}
             for lab, r in rows.items()}, indent=1))
    return 0


def main(argv=None) -> int:
    return run(parse(argv))


if __name__ == "__main__":
    sys.exit(main())
