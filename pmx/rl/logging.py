"""The policy trainer's run logs: its row and progress line per iteration (written through
``pmx.run.logger.RunLogger``: ``metrics.jsonl``, TensorBoard events) and PNG plots (learning curves;
o_ref human vs current over the motion) written into the run directory.

Motion libraries: the iteration's per-clip (C,) metrics (``clip/falls``, ``clip/episodes``,
``clip/failure_rate_ema``) go to ``clips.jsonl``, one row every ``clip_every`` iterations with the
clip ``names``, the window's ``fall_fraction`` (falls / ended episodes of each clip over the
iterations since the last row; NaN for a clip with none), ``episodes`` and the sampler's
``failure_rate_ema``; ``worst_clips.png`` plots the fall fraction of the worst clips over time."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from pmx.rl import compare
from pmx.rl.compare import load_rows
from pmx.run.logger import RunLogger
from pmx.run.metrics_log import drop_rows_after


CLIP_KEYS = ("clip/falls", "clip/episodes", "clip/failure_rate_ema")


def tb_scalars(row: dict) -> dict:
    """The TensorBoard scalars of a metrics.jsonl row: all but its counters and clock."""
    return {k: v for k, v in row.items() if k not in ("iteration", "wall_time")}


class PolicyLogger(RunLogger):
    """One ``metrics.jsonl`` row per iteration, keyed by ``iteration``; TensorBoard at ``env_steps``;
    ``clips.jsonl`` for a motion library."""

    def __init__(self, run_dir: Path, append: bool, resume_from: int | None = None,
                 clip_names: tuple[str, ...] | None = None, clip_every: int = 10):
        """``append`` continues a run's metrics.jsonl (and clips.jsonl); with ``resume_from`` (the
        checkpoint's iteration) their rows after that iteration are removed first, with a note.
        ``clip_names``: the motion library's clips, for clips.jsonl (written every ``clip_every``
        iterations when there are several clips)."""
        super().__init__(run_dir, "iteration", append=append, resume_from=resume_from)
        clips_path = self.run_dir / "clips.jsonl"
        if append and resume_from is not None:
            n = drop_rows_after(clips_path, "iteration", resume_from)
            if n:
                self.say(f"{clips_path}: removed {n} rows after iteration {resume_from} "
                         f"(run after the last finished checkpoint; they are run again)")
        self.clip_names = tuple(clip_names) if clip_names is not None and len(clip_names) > 1 else None
        self.clip_every = max(int(clip_every), 1)
        self.clips = open(clips_path, "a" if append else "w") if self.clip_names else None
        self._window = None   # falls and episodes per clip since the last clips.jsonl row
        self.t_last = time.perf_counter()

    def replay_tensorboard(self, rows: list[dict]) -> int:
        """TensorBoard scalars of ``rows`` already in metrics.jsonl (a portable state's carried rows,
        written by the exported run on another machine), so that ``tb/`` too shows the whole curve.
        Returns the number of rows replayed."""
        for row in rows:
            self.add_scalars(tb_scalars(row), int(row["env_steps"]))
        return len(rows)

    def log(self, iteration: int, env_steps: int, steps_this_iter: int, metrics: dict, stage_msg: str = ""):
        now = time.perf_counter()
        dt, self.t_last = now - self.t_last, now
        row = {"iteration": iteration, "env_steps": env_steps, "env_steps_per_s": steps_this_iter / max(dt, 1e-9),
               "wall_time": time.time()}
        row.update({k: float(v) for k, v in metrics.items() if np.ndim(v) == 0})
        self._log_clips(iteration, env_steps, metrics)
        self.write(row, env_steps, tb_scalars(row))
        terms = "  ".join(f"{k.split('/', 1)[1]}={row[k]:.4f}" for k in sorted(row)
                          if k.startswith("reward/") and k != "reward/step_mean")
        self.progress(
            f"[it {iteration:5d}] steps {env_steps:>11,}  {row['env_steps_per_s']:>9,.0f} st/s  "
            f"ret {row.get('episode/return', float('nan')):7.3f}  len {row.get('episode/length', float('nan')):6.1f}  "
            f"comp {row.get('episode/completion', float('nan')):.3f}  "
            f"stage {int(row.get('curriculum/stage', 1))}  |o_R-o_ref| {row.get('pressure/abs_error', float('nan')):.3f}  "
            f"kl {row.get('ppo/approx_kl', float('nan')):.4f} lr {row.get('ppo/learning_rate', float('nan')):.1e}"
            f"{'  ' + stage_msg if stage_msg else ''}\n    {terms}")
        return row

    def _log_clips(self, iteration: int, env_steps: int, metrics: dict):
        if self.clips is None or "clip/falls" not in metrics:
            return
        falls, eps = (np.asarray(metrics[k], np.float64) for k in ("clip/falls", "clip/episodes"))
        if self._window is not None:
            falls, eps = self._window[0] + falls, self._window[1] + eps
        self._window = (falls, eps, iteration, env_steps, np.asarray(metrics["clip/failure_rate_ema"]))
        if iteration % self.clip_every == 0:
            self._write_clip_row()

    def _write_clip_row(self):
        """One clips.jsonl row of the iterations since the last (also the partial window at close)."""
        if self._window is None:
            return
        falls, eps, iteration, env_steps, ema = self._window
        self._window = None
        frac = np.where(eps > 0, falls / np.maximum(eps, 1.0), np.nan)
        row = {"iteration": iteration, "env_steps": env_steps, "names": list(self.clip_names),
               "fall_fraction": [float(x) for x in frac], "episodes": [int(x) for x in eps],
               "failure_rate_ema": [float(x) for x in ema]}
        self.clips.write(json.dumps(row) + "\n")
        self.clips.flush()

    def close(self):   # idempotent: the trainer closes the log before its final save and on a stop
        if self.clips is not None and not self.clips.closed:
            self._write_clip_row()
            self.clips.close()
        super().close()


def read_metrics(run_dir: Path) -> list[dict]:
    """The run's metric rows ([] before the first iteration); see ``pmx.rl.compare.load_rows``."""
    if not (Path(run_dir) / "metrics.jsonl").is_file() or not (Path(run_dir) / "metrics.jsonl").stat().st_size:
        return []
    return load_rows(run_dir)


def write_plots(run_dir: Path, o_human: np.ndarray, o_ref: np.ndarray, fps: float, clip_names=None,
                clip_frames=None) -> list[Path]:
    """learning_curves.png, tracking_sigma.png (PBHC), o_ref.png (o_human / o_ref (C, T) or (T,):
    a few clips of a library) and worst_clips.png (libraries, from clips.jsonl)."""
    try:
        import matplotlib
    except ImportError:
        print("[pmx] matplotlib is not installed: no PNG plots (metrics.jsonl and tb/ hold the data)")
        return []
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    rows = read_metrics(run_dir)
    out = []
    if rows:
        steps = np.array([r["env_steps"] for r in rows])
        fig, axes = plt.subplots(2, 3, figsize=(15, 7))
        keys = ("episode/return", "episode/length", "episode/completion",
                "pressure/abs_error", "reward/step_mean", "episode/fall_fraction")
        for ax, key in zip(axes.flat, keys):
            label = compare.METRIC_LABELS[key]
            ax.plot(steps, [r.get(key, np.nan) for r in rows])
            ax.set_xlabel("env steps")
            ax.set_title(label)
            ax.grid(alpha=0.3)
        switch = [r["env_steps"] for r in rows if r.get("curriculum/switched", 0) > 0]
        for ax in axes.flat:
            for s in switch:
                ax.axvline(s, color="r", ls="--", lw=1)
        fig.tight_layout()
        fig.savefig(run_dir / "learning_curves.png", dpi=110)
        plt.close(fig)
        out.append(run_dir / "learning_curves.png")
        sigma_keys = sorted(k for k in rows[-1] if k.startswith("tracking/sigma/"))
        if sigma_keys:   # PBHC's adaptive tracking factors, relative to their initial values
            fig, ax = plt.subplots(figsize=(11, 4))
            for key in sigma_keys:
                v = np.array([r.get(key, np.nan) for r in rows])
                ema = np.array([r.get(key.replace("/sigma/", "/error_ema/"), np.nan) for r in rows])
                line, = ax.plot(steps, v / v[0], label=key.split("/")[-1])
                ax.plot(steps, ema / v[0], color=line.get_color(), ls=":", lw=1)
            ax.set_yscale("log")
            ax.set_xlabel("env steps")
            ax.set_ylabel("sigma / sigma at iteration 1")
            ax.set_title("adaptive tracking factors (solid: sigma = min(sigma, ema); dotted: error moving average)")
            ax.grid(alpha=0.3, which="both")
            ax.legend(fontsize=7, ncol=3)
            fig.tight_layout()
            fig.savefig(run_dir / "tracking_sigma.png", dpi=110)
            plt.close(fig)
            out.append(run_dir / "tracking_sigma.png")
    out.append(_o_ref_plot(run_dir, o_human, o_ref, fps, clip_names, clip_frames, plt))
    worst = _worst_clips_plot(run_dir, plt)
    if worst is not None:
        out.append(worst)
    return out


def _o_ref_plot(run_dir: Path, o_human, o_ref, fps: float, clip_names, clip_frames, plt, max_clips: int = 4) -> Path:
    """o_ref.png: human vs current o_ref over the motion; for a library, the ``max_clips`` clips
    whose o_ref moved most (mean |o_ref - o_human| over their frames), one panel each."""
    o_human, o_ref = np.atleast_2d(np.asarray(o_human)), np.atleast_2d(np.asarray(o_ref))
    c = o_human.shape[0]
    frames = np.full(c, o_human.shape[1]) if clip_frames is None else np.asarray(clip_frames, int)
    names = [f"clip {i}" for i in range(c)] if clip_names is None else list(clip_names)
    moved = [np.mean(np.abs(o_ref[i, :frames[i]] - o_human[i, :frames[i]])) for i in range(c)]
    shown = sorted(np.argsort(-np.asarray(moved), kind="stable")[:max_clips]) if c > 1 else [0]
    fig, axes = plt.subplots(len(shown), 1, figsize=(11, 3.5 * len(shown)), squeeze=False)
    for ax, i in zip(axes[:, 0], shown):
        t = np.arange(frames[i]) / fps
        ax.plot(t, o_human[i, :frames[i]], label="human o_ref (motion file)", lw=1.5)
        ax.plot(t, o_ref[i, :frames[i]], label="current o_ref (curriculum)", lw=1.5)
        ax.axhline(1.0, color="k", lw=0.5)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("pressure offset")
        title = "pressure reference: 0 = left foot, 1 = right foot, (0,1) both, 2 = airborne"
        ax.set_title(title if c == 1 else f"{names[i]} (mean |o_ref - o_human| {moved[i]:.3f}; {title})", fontsize=9)
        ax.legend()
    fig.tight_layout()
    fig.savefig(run_dir / "o_ref.png", dpi=110)
    plt.close(fig)
    return run_dir / "o_ref.png"


def read_clip_rows(run_dir: Path) -> list[dict]:
    """The rows of a run's clips.jsonl ([] when absent)."""
    path = Path(run_dir) / "clips.jsonl"
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def worst_clips(rows: list[dict], count: int = 8) -> list[int]:
    """Indices of the ``count`` clips with the highest fall fraction over the last quarter of the
    clips.jsonl ``rows`` (falls and episodes pooled over those rows; clips without episodes last)."""
    tail = rows[-max(len(rows) // 4, 1):]
    eps = np.sum([r["episodes"] for r in tail], axis=0).astype(float)
    falls = np.sum([np.nan_to_num(np.asarray(r["fall_fraction"], float)) * np.asarray(r["episodes"]) for r in tail],
                   axis=0)
    frac = np.where(eps > 0, falls / np.maximum(eps, 1.0), -1.0)
    return [int(i) for i in np.argsort(-frac, kind="stable")[:count]]


def _worst_clips_plot(run_dir: Path, plt, count: int = 8):
    rows = read_clip_rows(run_dir)
    if not rows:
        return None
    fig, ax = plt.subplots(figsize=(11, 4.5))
    steps = np.array([r["env_steps"] for r in rows])
    for i in worst_clips(rows, count):
        ax.plot(steps, [r["fall_fraction"][i] for r in rows], label=rows[-1]["names"][i], lw=1.2)
    ax.set_xlabel("env steps")
    ax.set_ylabel("fall fraction of the clip's ended episodes")
    ax.set_title(f"the {min(count, len(rows[-1]['names']))} clips with the most falls (last quarter of training)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(run_dir / "worst_clips.png", dpi=110)
    plt.close(fig)
    return run_dir / "worst_clips.png"
