"""The policy trainer's run logs: its row and progress line per iteration (written through
``pmx.run.logger.RunLogger``: ``metrics.jsonl``, TensorBoard events) and PNG plots (learning curves;
o_ref human vs current over the motion) written into the run directory."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from pmx.run.logger import RunLogger


class PolicyLogger(RunLogger):
    """One ``metrics.jsonl`` row per iteration, keyed by ``iteration``; TensorBoard at ``env_steps``."""

    def __init__(self, run_dir: Path, append: bool, resume_from: int | None = None):
        """``append`` continues a run's metrics.jsonl; with ``resume_from`` (the checkpoint's
        iteration) its rows after that iteration are removed first, with a note."""
        super().__init__(run_dir, "iteration", append=append, resume_from=resume_from)
        self.t_last = time.perf_counter()

    def log(self, iteration: int, env_steps: int, steps_this_iter: int, metrics: dict, stage_msg: str = ""):
        now = time.perf_counter()
        dt, self.t_last = now - self.t_last, now
        row = {"iteration": iteration, "env_steps": env_steps, "env_steps_per_s": steps_this_iter / max(dt, 1e-9),
               "wall_time": time.time()}
        row.update({k: float(v) for k, v in metrics.items()})
        self.write(row, env_steps, {k: v for k, v in row.items() if k not in ("iteration", "wall_time")})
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


def read_metrics(run_dir: Path) -> list[dict]:
    """The run's metric rows ([] before the first iteration); see ``pmx.rl.compare.load_rows``."""
    from pmx.rl.compare import load_rows
    if not (Path(run_dir) / "metrics.jsonl").is_file() or not (Path(run_dir) / "metrics.jsonl").stat().st_size:
        return []
    return load_rows(run_dir)


def write_plots(run_dir: Path, o_human: np.ndarray, o_ref: np.ndarray, fps: float) -> list[Path]:
    try:
        import matplotlib
    except ImportError:
        print("[pmx] matplotlib is not installed: no PNG plots (metrics.jsonl and tb/ hold the data)")
        return []
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pmx.rl import compare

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
    t = np.arange(len(o_human)) / fps
    fig, ax = plt.subplots(figsize=(11, 3.5))
    ax.plot(t, o_human, label="human o_ref (motion file)", lw=1.5)
    ax.plot(t, o_ref, label="current o_ref (curriculum)", lw=1.5)
    ax.axhline(1.0, color="k", lw=0.5)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("pressure offset")
    ax.set_title("pressure reference: 0 = left foot, 1 = right foot, (0,1) both, 2 = airborne")
    ax.legend()
    fig.tight_layout()
    fig.savefig(run_dir / "o_ref.png", dpi=110)
    plt.close(fig)
    out.append(run_dir / "o_ref.png")
    return out
