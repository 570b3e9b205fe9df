"""``python -m pmx.eval worst RESULT.json``: the clips of a library evaluation that the policy tracks
worst, as a horizontal bar chart of their SR and MC (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pmx.eval.table import load_result


Metric = Literal["SR", "MC"]


def worst_clips(data: dict, n: int = 10, by: Metric = "SR") -> list[tuple[str, float, float]]:
    """(clip name, SR, MC) of the ``n`` worst clips of a ``pmx.eval policy`` result, worst first:
    sorted by ``by`` ("SR" or "MC") ascending, ties by the other metric, then by name."""
    if by not in ("SR", "MC"):
        raise ValueError(f"by must be 'SR' or 'MC', got {by!r}")
    if n < 1:
        raise ValueError(f"n must be at least 1, got {n}")
    other = "MC" if by == "SR" else "SR"
    clips = [(str(r.get("name", Path(k).stem)), float(r["summary"]["SR"]), float(r["summary"]["MC"]))
             for k, r in data["motions"].items()]
    key = {"SR": 1, "MC": 2}
    clips.sort(key=lambda c: (c[key[by]], c[key[other]], c[0]))
    return clips[:n]


def plot_worst(result_path, out, n: int = 10, by: Metric = "SR") -> Path:
    """Write the chart of ``worst_clips`` of the result file ``result_path`` to ``out`` (png/pdf/svg)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    data = load_result(result_path)
    clips = worst_clips(data, n, by)
    names = [c[0] for c in clips][::-1]          # worst at the top
    sr, mc = np.array([c[1] for c in clips][::-1]), np.array([c[2] for c in clips][::-1])
    y = np.arange(len(clips))
    fig, ax = plt.subplots(figsize=(7.0, 0.9 + 0.32 * len(clips)))
    ax.barh(y + 0.2, sr, height=0.38, label="SR", color="tab:blue")
    ax.barh(y - 0.2, mc, height=0.38, label="MC", color="tab:orange")
    ax.set_yticks(y, names, fontsize=8)
    ax.set_xlim(0.0, 1.0)
    ax.set_xlabel("success rate (SR) / motion completion (MC)")
    agg = (data.get("aggregate") or {}).get("summary") or {}
    extra = f"; all clips: SR {agg['SR']:.3f}, MC {agg['MC']:.3f} (duration-weighted)" if "SR" in agg else ""
    ax.set_title(f"{len(clips)} worst of {len(data['motions'])} clips by {by} "
                 f"({data.get('policy', '?')}, {data.get('reference', 'reference')}){extra}", fontsize=8)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out
