"""``python -m experiments.advantage_estimators RUNS_DIR --out RESULTS_DIR``: the runs of
``experiments/advantage_estimators.sh`` (``RUNS_DIR/<policy>_<advantage>_s<seed>/``) side by side:
``curves.json`` (per run and iteration: episode return, fall fraction, episode length, reward per
step, learning rate, KL), ``summary.md`` (per policy and update, each seed's and the mean's return
and fall fraction over the last ``--tail`` iterations, and the first iteration whose trailing
``--window`` mean fall fraction is at or below ``--fall-threshold`` for the rest of the run) and
``curves.png`` (return and fall fraction per iteration, one panel per policy, a line per run).
The summary's columns: each run's mean return and fall fraction over its first and last ``--tail``
iterations and its median learning rate over the last, then the mean and the standard deviation
over the seeds."""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np

from pmx.rl.compare import load_rows

RUN = re.compile(r"^(?P<policy>\w+?)_(?P<advantage>gae|brax)_s(?P<seed>\d+)$")
KEYS = ("episode/return", "episode/fall_fraction", "episode/length", "reward/step_mean", "ppo/learning_rate",
        "ppo/approx_kl")


def collect(runs_dir: Path) -> dict:
    """``{run name: {"policy", "advantage", "seed", "iteration": [...], key: [...]}}`` of every run found."""
    out = {}
    for d in sorted(p for p in runs_dir.iterdir() if p.is_dir() and RUN.match(p.name)):
        if not (d / "metrics.jsonl").is_file():
            continue
        rows = load_rows(d)
        m = RUN.match(d.name)
        out[d.name] = dict(policy=m["policy"], advantage=m["advantage"], seed=int(m["seed"]),
                           iteration=[r["iteration"] for r in rows],
                           **{k: [r.get(k, float("nan")) for r in rows] for k in KEYS})
    return out


def settled_at(falls, window: int, threshold: float):
    """The first iteration (1-based) from which the trailing ``window`` mean of ``falls`` stays at or
    below ``threshold`` to the end; None if it never does."""
    f = np.asarray(falls, float)
    if len(f) < window:
        return None
    mean = np.convolve(f, np.ones(window) / window, mode="valid")   # mean[i]: iterations i .. i+window-1
    ok = mean <= threshold
    if not ok[-1]:
        return None
    last_bad = np.flatnonzero(~ok)
    return int((last_bad[-1] + 1 if len(last_bad) else 0) + window)


def summary(curves: dict, tail: int, window: int, threshold: float) -> str:
    lines = [f"| policy | update | seed | return, first {tail} | return, last {tail} | fall fraction, first {tail} | "
             f"fall fraction, last {tail} | learning rate, last {tail} (median) | "
             f"falls <= {threshold:g} ({window}-iteration mean) from iteration |",
             "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    groups = {}
    for name, c in curves.items():
        groups.setdefault((c["policy"], c["advantage"]), []).append(c)
    for (policy, adv), runs in sorted(groups.items()):
        cols = []
        for c in sorted(runs, key=lambda c: c["seed"]):
            ret, fall = np.asarray(c["episode/return"], float), np.asarray(c["episode/fall_fraction"], float)
            row = [np.nanmean(ret[:tail]), np.nanmean(ret[-tail:]), np.nanmean(fall[:tail]), np.nanmean(fall[-tail:]),
                   np.nanmedian(np.asarray(c["ppo/learning_rate"], float)[-tail:])]
            at = settled_at(fall, window, threshold)
            cols.append(row)
            lines.append(f"| {policy} | {adv} | {c['seed']} | " + " | ".join(f"{v:.3f}" for v in row[:4])
                         + f" | {row[4]:.1e} | {at if at else '-'} |")
        m, sd = np.mean(cols, axis=0), np.std(cols, axis=0)
        lines.append(f"| {policy} | {adv} | mean +- sd | " + " | ".join(f"{a:.3f} +- {b:.3f}" for a, b in zip(m[:4], sd[:4]))
                     + f" | {m[4]:.1e} | |")
    return "\n".join(lines) + "\n"


def plot(curves: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    policies = sorted({c["policy"] for c in curves.values()})
    fig, axes = plt.subplots(2, len(policies), figsize=(5.5 * len(policies), 7), squeeze=False, sharex=True)
    colors = {"gae": "tab:blue", "brax": "tab:orange"}
    for j, policy in enumerate(policies):
        for name, c in sorted(curves.items()):
            if c["policy"] != policy:
                continue
            style = dict(color=colors[c["advantage"]], lw=1.2, ls="-" if c["seed"] == 0 else "--",
                         label=f"{c['advantage']} seed {c['seed']}")
            axes[0, j].plot(c["iteration"], c["episode/return"], **style)
            axes[1, j].plot(c["iteration"], c["episode/fall_fraction"], **style)
        axes[0, j].set_title(f"{policy}: mean episode return")
        axes[1, j].set_title(f"{policy}: fraction of ended episodes that fell")
        axes[1, j].set_xlabel("iteration")
        axes[0, j].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.advantage_estimators", description=__doc__)
    ap.add_argument("runs", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--tail", type=int, default=10)
    ap.add_argument("--window", type=int, default=5)
    ap.add_argument("--fall-threshold", type=float, default=0.01)
    a = ap.parse_args(argv)
    curves = collect(a.runs)
    if not curves:
        print(f"error: {a.runs}: no <policy>_<gae|brax>_s<seed> runs with a metrics.jsonl", file=sys.stderr)
        return 2
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "curves.json").write_text(json.dumps(curves, indent=0))
    text = summary(curves, a.tail, a.window, a.fall_threshold)
    (a.out / "summary.md").write_text(text)
    plot(curves, a.out / "curves.png")
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
