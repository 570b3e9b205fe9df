"""``python -m pmx.rl.compare RUN [RUN ...] --out curves.png``: learning curves of several training
runs on common axes (episode length, episode completion, fall fraction, episode return,
|o_R - o_ref|; panels no run logged are left out), against env steps and against training time (the
rows' own durations: the time between the commands of a resumed or continued run is not counted),
with each run's curriculum switch marked. A RUN is a run directory (its ``metrics.jsonl``, or
``metrics.jsonl.gz`` where that is all it has) or a ``metrics.jsonl`` / ``metrics.jsonl.gz`` file;
``--labels`` names them (default: the run directory's or the file's name). A text summary per run
is printed: iterations, env steps, the iteration (and seconds after the first iteration) from which
the fall fraction, averaged over the trailing ``--window`` iterations, stayed at or below
``--fall-threshold`` for the rest of the run, the last values, env-steps/s (median per iteration,
overall), the mean fall fraction of the last ``--tail`` iterations and the learning rate's spread.
The per-iteration fall fraction of a converged policy still flickers around the threshold (a few
falls among some hundred ended episodes), hence the window; ``--window 1`` asks that every single
iteration stays below."""

from __future__ import annotations

import dataclasses
import gzip
import inspect
import json
import sys
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro

from pmx.flag_types import PositiveInt

# plot titles of the logged metrics (this figure and the trainer's learning_curves.png)
METRIC_LABELS = {
    "episode/length": "mean episode length (steps)",
    "episode/completion": "episode completion (steps run / steps to the clip's end)",
    "episode/fall_fraction": "fraction of ended episodes that fell",
    "episode/return": "mean episode return",
    "pressure/abs_error": "|o_R - o_ref|",
    "reward/step_mean": "mean reward per step",
}
PANELS = tuple((k, METRIC_LABELS[k]) for k in ("episode/length", "episode/completion", "episode/fall_fraction",
                                               "episode/return", "pressure/abs_error"))


class RunError(ValueError):
    pass


def load_rows(src) -> list[dict]:
    """Metric rows of a run directory or of a metrics.jsonl(.gz) file; a clear error otherwise."""
    path = Path(src)
    if path.is_dir():
        plain = path / "metrics.jsonl"
        path = plain if plain.is_file() or not (path / "metrics.jsonl.gz").is_file() else path / "metrics.jsonl.gz"
    if not path.is_file():
        raise RunError(f"{path}: no such metrics file (expected a run directory or a metrics.jsonl[.gz])")
    opener = gzip.open if path.suffix == ".gz" else open
    rows = []
    with opener(path, "rt") as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError as e:
                raise RunError(f"{path}: line {n} is not JSON ({e.msg})") from None
    if not rows:
        raise RunError(f"{path}: no metric rows")
    for key in ("iteration", "env_steps", "wall_time"):
        if key not in rows[0]:
            raise RunError(f"{path}: rows lack {key!r} (not a pmx.train_policy metrics file?)")
    return rows


def trailing_mean(x: np.ndarray, window: int) -> np.ndarray:
    """Mean of the finite values of x[max(0, i - window + 1) : i + 1] for every i (shorter windows
    at the start)."""
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    x = np.asarray(x, float)
    padded = np.concatenate([np.full(window - 1, np.nan), x])
    views = np.lib.stride_tricks.sliding_window_view(padded, window)
    valid = np.isfinite(views)
    n = valid.sum(axis=1)
    total = np.where(valid, views, 0.0).sum(axis=1)
    # rows without a value (no episode ended) are left out of their windows; a window of none is NaN
    return np.where(n > 0, total / np.maximum(n, 1), np.nan)


def settled_index(rows: list[dict], threshold: float, window: int = 1) -> int | None:
    """Index of the first row from which the fall fraction (trailing mean over ``window`` rows) stays
    <= threshold until the end of the run; None if the run ends above it."""
    fall = np.array([r.get("episode/fall_fraction", np.nan) for r in rows], float)
    ok = trailing_mean(fall, window) <= threshold
    if not ok[-1]:
        return None
    bad = np.nonzero(~ok)[0]
    return 0 if len(bad) == 0 else int(bad[-1]) + 1


def settled_iteration(rows: list[dict], threshold: float, window: int = 1) -> int | None:
    """The iteration number of :func:`settled_index`'s row."""
    i = settled_index(rows, threshold, window)
    return None if i is None else int(rows[i]["iteration"])


def elapsed(rows: list[dict]) -> np.ndarray:
    """Seconds of training after the first iteration at each row: the sum of the later rows' own
    durations (a row's env steps over its env-steps/s, i.e. the time since the row before, compiles
    and checkpoints included). The time between the commands of a run that was resumed, or continued
    on another machine from its portable state, is not counted, as wall-clock differences would.
    Rows without env-steps/s fall back to the wall-clock difference."""
    wall = np.array([r["wall_time"] for r in rows], float)
    out = np.zeros(len(rows))
    for i in range(1, len(rows)):
        sps, d_steps = rows[i].get("env_steps_per_s"), rows[i]["env_steps"] - rows[i - 1]["env_steps"]
        dt = d_steps / sps if sps and np.isfinite(sps) and sps > 0 and d_steps > 0 else wall[i] - wall[i - 1]
        out[i] = out[i - 1] + dt
    return out


TAIL = 200   # iterations at the end of a run that the summary's mean fall fraction covers (--tail)


def summary(label: str, rows: list[dict], threshold: float, window: int = 1, tail: int = TAIL) -> str:
    last = rows[-1]
    secs = elapsed(rows)
    t = secs[-1]
    i = settled_index(rows, threshold, window)
    what = f"falls <= {threshold:g}" + (f" (mean of {window} iterations)" if window > 1 else "")
    settled = "never" if i is None else f"iteration {rows[i]['iteration']} ({secs[i]:.0f} s)"
    switch = [f"{r['iteration']} ({secs[j]:.0f} s)"
              for j, r in enumerate(rows) if r.get("curriculum/switched", 0) > 0]
    return (f"{label}: {last['iteration']} iterations, {last['env_steps']:,} env steps, "
            f"{t:.0f} s after the first iteration; {what} from {settled}; "
            f"curriculum switch at {switch[0] if switch else 'none'}; last: "
            f"length {last.get('episode/length', float('nan')):.1f}, "
            f"completion {last.get('episode/completion', float('nan')):.3f}, "
            f"falls {last.get('episode/fall_fraction', float('nan')):.3f}, "
            f"return {last.get('episode/return', float('nan')):.2f}, "
            f"|o_R-o_ref| {last.get('pressure/abs_error', float('nan')):.3f}\n"
            f"  {throughput_and_tail(rows, tail)}")


def throughput_and_tail(rows: list[dict], tail: int = TAIL) -> str:
    """Env-steps/s of the run (per-iteration median, and overall after the first, compiling
    iteration, checkpoints and logging included), the mean fall fraction over the last ``tail``
    iterations, and the learning rate's median and 5th-95th percentiles after the first 20."""
    sps = np.array([r.get("env_steps_per_s", np.nan) for r in rows[1:]], float)
    span = elapsed(rows)[-1]
    overall = (rows[-1]["env_steps"] - rows[0]["env_steps"]) / span if span > 0 else float("nan")
    falls = np.array([r.get("episode/fall_fraction", np.nan) for r in rows[-tail:]], float)
    lr = np.array([r.get("ppo/learning_rate", np.nan) for r in rows[20:] or rows], float)
    lr_txt = ("n/a" if not np.isfinite(lr).any() else
              "{1:.1e} ({0:.1e} - {2:.1e})".format(*np.nanpercentile(lr, [5, 50, 95])))
    med = f"{np.nanmedian(sps):,.0f}" if np.isfinite(sps).any() else "n/a"
    return (f"env-steps/s: median per iteration {med}, overall {overall:,.0f}; "
            f"last {min(tail, len(rows))} iterations: mean falls {np.nanmean(falls):.4f}; "
            f"learning rate median (5th - 95th percentile) {lr_txt}")


def plot(runs: dict[str, list[dict]], out: Path, title: str = "") -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # panels of metrics that none of the runs logged (e.g. runs older than the metric) are left out
    panels = [(k, n) for k, n in PANELS if any(k in r for rows in runs.values() for r in rows)] or list(PANELS)
    fig, axes = plt.subplots(2, len(panels), figsize=(4.2 * len(panels), 7), squeeze=False)
    for label, rows in runs.items():
        steps = np.array([r["env_steps"] for r in rows], float)
        secs = elapsed(rows)
        switch = [i for i, r in enumerate(rows) if r.get("curriculum/switched", 0) > 0]
        for col, (key, name) in enumerate(panels):
            y = np.array([r.get(key, np.nan) for r in rows], float)
            for row_i, x in enumerate((steps, secs)):
                ax = axes[row_i, col]
                (line,) = ax.plot(x, y, label=label, lw=1.3)
                for i in switch:
                    ax.axvline(x[i], color=line.get_color(), ls="--", lw=0.8)
                ax.set_title(name, fontsize=10)
                ax.set_xlabel("env steps" if row_i == 0 else "training seconds after the first (compiling) iteration")
                ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=9)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


@dataclasses.dataclass(frozen=True)
class CompareArgs:
    """The command's options (tyro; ``--help`` shows the docstrings)."""
    runs: Annotated[tyro.conf.Positional[tuple[str, ...]], tyro.conf.arg(metavar="RUN [RUN ...]",
                                                                         help_behavior_hint="(required)")]
    """run directories or metrics.jsonl[.gz] files"""
    out: Annotated[str, tyro.conf.arg(metavar="FILE")]
    """PNG to write"""
    labels: Annotated[tuple[str, ...] | None, tyro.conf.arg(
        metavar="LABEL [LABEL ...]", help_behavior_hint="(default: the run directory's or the file's name)")] = None
    """one label per run"""
    title: str = inspect.signature(plot).parameters["title"].default
    """figure title"""
    fall_threshold: float = 0.01
    """the fall fraction a run must stay at or below to count as settled"""
    tail: PositiveInt = TAIL
    """iterations at the end the mean fall fraction covers"""
    window: int = 20
    """iterations the fall fraction is averaged over for the settling rule (1: every single iteration)"""


PROG = "python -m pmx.rl.compare"


def parse(argv=None) -> CompareArgs:
    """The command's options; a bad value: tyro's message naming the flag, SystemExit(2)."""
    return tyro.cli(CompareArgs, args=argv, prog=PROG, description=__doc__)


def main(argv=None) -> int:
    args = parse(argv)
    if not args.runs:
        print(f"{PROG}: error: the following arguments are required: RUN", file=sys.stderr)
        return 2
    if args.window < 1:
        print(f"error: --window must be >= 1, got {args.window}", file=sys.stderr)
        return 2
    if args.labels and len(args.labels) != len(args.runs):
        print(f"error: {len(args.labels)} labels for {len(args.runs)} runs", file=sys.stderr)
        return 2
    runs = {}
    try:
        for i, src in enumerate(args.runs):
            path = Path(src)
            label = args.labels[i] if args.labels else (path.name if path.is_dir() else path.name.split(".")[0])
            runs[label] = load_rows(src)
    except RunError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for label, rows in runs.items():
        print(summary(label, rows, args.fall_threshold, args.window, args.tail))
    print(f"wrote {plot(runs, Path(args.out), args.title)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
