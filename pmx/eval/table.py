"""The paper's comparison tables (Reference x Control Policy rows, eight metric columns) from the JSON
files that ``python -m pmx.eval policy`` writes.

Each JSON holds one policy evaluated on one or more motions of one reference source. A row's value
is the mean over the selected motions of the per-motion summaries (SR: fraction of successful
trials; MC, FCA: means over trials; error metrics divided by MC per motion, as the paper does).
``mode="aggregate"`` takes instead the library's duration-weighted aggregate
(``pmx.eval.metrics.duration_weighted``; recomputed over the selected motions from their recorded
durations when ``motions`` is given), ``mode="clips"`` gives one row per (result, clip), marks
compared between the rows of the same clip.
Within each group of rows that share a reference (or a policy, ``group="policy"``) the best value
of each column is marked first and the second best second, like the paper's cell colours: ``*`` / ``+``
in text, bold / italic in Markdown, ``\\cellcolor{First}`` / ``\\cellcolor{Second}`` in LaTeX.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Literal

from pmx.eval.metrics import duration_weighted

COLUMNS = ("SR", "MC", "FCA", "RPE", "RVE", "WMPJPE", "MJAE", "PMPJPE")
# the columns of an evaluation with ``--ground-truth`` (against the ground-truth motion), shown when a row has them
GT_COLUMNS = ("WMPJPE_gt", "FCA_gt")
ALL_COLUMNS = COLUMNS + GT_COLUMNS
HIGHER_IS_BETTER = {"SR": True, "MC": True, "FCA": True, "FCA_gt": True}
POLICY_NAMES = {"pbhc": "PBHC", "psp": "PSP", "beyondmimic": "BeyondMimic", "reference-following": "Open-loop PD"}
# the paper's order of the control policies within a reference (Table 5); others follow by name
POLICY_ORDER = ("PBHC", "BeyondMimic", "PSP")


def policy_rank(name: str) -> tuple:
    return (POLICY_ORDER.index(name), "") if name in POLICY_ORDER else (len(POLICY_ORDER), name)


def find_results(paths) -> list[Path]:
    """JSON files named directly, or every ``eval/*.json`` inside the given run folders."""
    out = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted((p / "eval").glob("*.json")) if (p / "eval").is_dir() else sorted(p.glob("*.json"))
            if not found:
                raise FileNotFoundError(f"{p}: no evaluation JSON (expected {p / 'eval'}/*.json; run "
                                        f"`python -m pmx.eval policy --run {p} ...` first)")
            out += found
        elif p.is_file():
            out.append(p)
        else:
            raise FileNotFoundError(f"{p}: no such file or run folder")
    return out


def load_result(path: Path) -> dict:
    try:
        data = json.loads(Path(path).read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not a JSON file ({e})") from None
    if not isinstance(data, dict) or not isinstance(data.get("motions"), dict) or not data["motions"]:
        raise ValueError(f"{path}: not a `python -m pmx.eval policy` result (no 'motions')")
    return data


def _motion_matches(key: str, wanted: str) -> bool:
    return key == wanted or Path(key).stem == Path(wanted).stem or Path(key).name == wanted


def _select(data: dict, path, motions=None) -> list[str]:
    keys = list(data["motions"])
    if not motions:
        return keys
    sel = []
    for m in motions:
        hit = [k for k in keys if _motion_matches(k, m) or data["motions"][k].get("name") == m]
        if not hit:
            raise ValueError(f"{path}: motion {m!r} was not evaluated in this run (it has "
                             f"{[data['motions'][k].get('name', Path(k).name) for k in keys]})")
        sel += [k for k in hit if k not in sel]
    return sel


def row_values(data: dict, path, motions=None) -> dict:
    """Mean of each column over the selected motions (None where no motion has the value)."""
    keys = _select(data, path, motions)
    out = {}
    for c in ALL_COLUMNS:
        vals = [data["motions"][k]["summary"].get(c) for k in keys]
        vals = [float(v) for v in vals if v is not None]
        out[c] = sum(vals) / len(vals) if vals else None
    out["n_motions"] = len(keys)
    return out


def aggregate_values(data: dict, path, motions=None) -> dict:
    """The duration-weighted aggregate row of a library result: the stored ``aggregate`` or, for
    selected ``motions``, ``metrics.duration_weighted`` of their summaries and recorded durations.
    A result of one motion (e.g. written before library evaluation) is its own aggregate."""
    keys = _select(data, path, motions)
    stored = data.get("aggregate")
    if not motions and isinstance(stored, dict) and isinstance(stored.get("summary"), dict):
        summary = stored["summary"]
    elif len(keys) == 1:
        summary = data["motions"][keys[0]]["summary"]
    else:
        missing = [k for k in keys if "duration_s" not in data["motions"][k]]
        if missing:
            raise ValueError(f"{path}: no duration recorded for {missing} (a result written before library "
                             f"evaluation): its duration-weighted aggregate is unknown; drop --aggregate")
        summary = duration_weighted([data["motions"][k]["summary"] for k in keys],
                                    [data["motions"][k]["duration_s"] for k in keys])
    out = {c: (None if summary.get(c) is None else float(summary[c])) for c in ALL_COLUMNS}
    out["n_motions"] = len(keys)
    return out


def build_rows(paths, motions=None, labels=None, mode: str = "mean") -> list[dict]:
    """One row per result JSON (``mode`` "mean": the mean over its motions; "aggregate": its
    duration-weighted aggregate) or one per result and clip ("clips"); ``labels`` (one per entry of
    ``paths``) replaces the policy's name in the rows of that entry (e.g. two PBHC runs that differ
    in one setting)."""
    if mode not in ("mean", "aggregate", "clips"):
        raise ValueError(f"unknown row mode {mode!r} (mean | aggregate | clips)")
    paths = list(paths)
    if labels is not None and len(labels) != len(paths):
        raise ValueError(f"{len(labels)} labels for {len(paths)} runs: give one label per run")
    rows = []
    for i, entry in enumerate(paths):
        for path in find_results([entry]):
            data = load_result(path)
            policy = str(data.get("policy", "?"))
            name = labels[i] if labels is not None else POLICY_NAMES.get(policy, policy)
            base = {"reference": str(data.get("reference", "reference")), "policy": name, "file": str(path)}
            if mode == "clips":
                for k in _select(data, path, motions):
                    clip = str(data["motions"][k].get("name", Path(k).stem))
                    rows.append({**base, "clip": clip, **row_values(data, path, [k])})
            elif mode == "aggregate":
                rows.append({**base, **aggregate_values(data, path, motions)})
            else:
                rows.append({**base, **row_values(data, path, motions)})
    return rows


def table_columns(rows: list[dict]) -> tuple[str, ...]:
    """The eight columns, and the ground-truth ones when a row has a value there."""
    return COLUMNS + tuple(c for c in GT_COLUMNS if any(r.get(c) is not None for r in rows))


def rank_marks(rows: list[dict], group: str = "reference") -> list[dict]:
    """Per row, per column: 1 (best in its group), 2 (second) or 0."""
    cols = table_columns(rows)
    marks = [dict.fromkeys(cols, 0) for _ in rows]
    groups: dict[str, list[int]] = {}
    for i, r in enumerate(rows):
        groups.setdefault((r[group] if group != "none" else "", r.get("clip")), []).append(i)
    for idx in groups.values():
        if len(idx) < 2:
            continue
        for c in cols:
            have = [i for i in idx if rows[i].get(c) is not None]
            sign = -1.0 if HIGHER_IS_BETTER.get(c, False) else 1.0
            distinct = sorted({round(sign * rows[i][c], 12) for i in have})
            for i in have:
                v = round(sign * rows[i][c], 12)
                if distinct and v == distinct[0]:
                    marks[i][c] = 1
                elif len(distinct) > 1 and len(idx) > 2 and v == distinct[1]:
                    marks[i][c] = 2
    return marks


def _cell(v, mark: int, fmt: str) -> str:
    s = "n/a" if v is None else f"{v:.4f}"
    if fmt == "markdown":
        return f"**{s}**" if mark == 1 else (f"_{s}_" if mark == 2 else s)
    if fmt == "latex":
        return ("\\cellcolor{First}" if mark == 1 else "\\cellcolor{Second}" if mark == 2 else "") + s
    return s + ("*" if mark == 1 else "+" if mark == 2 else " ")


Format = Literal["text", "markdown", "latex"]
Group = Literal["reference", "policy", "none"]


def format_table(rows: list[dict], fmt: Format = "text", group: Group = "reference") -> str:
    """The table of ``build_rows``' rows; rows of ``mode="clips"`` get a Clip column (marks and
    separators per group and clip)."""
    if fmt not in ("text", "markdown", "latex"):
        raise ValueError(f"unknown table format {fmt!r} (text | markdown | latex)")
    key = (lambda r: (r[group] if group != "none" else "", r.get("clip") or ""))
    rows = sorted(rows, key=lambda r: (*key(r), r["reference"], policy_rank(r["policy"])))
    marks = rank_marks(rows, group)
    cols = table_columns(rows)
    arrows = {c: "↑" if HIGHER_IS_BETTER.get(c, False) else "↓" for c in cols}
    clips = any("clip" in r for r in rows)
    heads = ["Reference"] + (["Clip"] if clips else []) + ["Control Policy"]
    labels = [[r["reference"]] + ([r.get("clip", "")] if clips else []) + [r["policy"]] for r in rows]
    lines = []
    if fmt == "text":
        widths = [max([len(h)] + [len(lab[j]) for lab in labels]) for j, h in enumerate(heads)]
        lines.append("  ".join(f"{h:{w}s}" for h, w in zip(heads, widths)) + "  "
                     + "  ".join(f"{c + arrows[c]:>{max(8, len(c) + 1)}s}" for c in cols))
        prev = None
        for r, lab, m in zip(rows, labels, marks):
            if group != "none" and prev is not None and key(r) != prev:
                lines.append("-" * len(lines[0]))
            prev = key(r) if group != "none" else None
            lines.append("  ".join(f"{x:{w}s}" for x, w in zip(lab, widths)) + "  "
                         + "  ".join(f"{_cell(r[c], m[c], fmt):>{max(8, len(c) + 1)}s}" for c in cols))
        lines.append("(* best, + second best within each group; errors divided by MC as in the paper)")
    elif fmt == "markdown":
        lines.append("| " + " | ".join(heads) + " | " + " | ".join(c + " " + arrows[c] for c in cols) + " |")
        lines.append("| " + " | ".join("---" for _ in heads) + " | " + " | ".join("---:" for _ in cols) + " |")
        for r, lab, m in zip(rows, labels, marks):
            lines.append("| " + " | ".join(lab) + " | " + " | ".join(_cell(r[c], m[c], fmt) for c in cols) + " |")
    else:
        hdr = {True: "$\\uparrow$", False: "$\\downarrow$"}
        lines += ["\\begin{tabular}{" + "l" * len(heads) + "c" * len(cols) + "}", "\\toprule",
                  " & ".join(heads) + " & " + " & ".join(f"{c} {hdr[HIGHER_IS_BETTER.get(c, False)]}" for c in cols) + " \\\\",
                  "\\midrule"]
        prev = None
        for r, lab, m in zip(rows, labels, marks):
            if group != "none" and prev is not None and key(r) != prev:
                lines.append("\\midrule")
            prev = key(r) if group != "none" else None
            lines.append(" & ".join(lab) + " & " + " & ".join(_cell(r[c], m[c], fmt) for c in cols) + " \\\\")
        lines += ["\\bottomrule", "\\end{tabular}"]
    return "\n".join(lines)
