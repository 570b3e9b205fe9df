"""CPU-MuJoCo evaluation of one policy bundle over the clips of a motion library, in worker processes.

Every clip is evaluated from its frame 0 by ``pmx.eval.rollout.CpuEvaluator`` under the run's
``EnvConfig`` (``pmx.eval.rollout.bundle_env_config``, resolved once: an older bundle warns once and
gets the defaults). Trial ``i`` of every clip is
seeded by ``(settings.seed, i)`` alone, so a clip's result depends on nothing but the clip, the bundle
and the settings: ``jobs`` worker processes (spawned, each with its own copy of the bundle; clips
handed out longest first) give exactly what one process gives. The library's aggregate is
``pmx.eval.metrics.duration_weighted`` of the per-clip summaries.

``library`` is a ``pmx.motion.library.MotionLibrary`` (``names``, ``motions``, ``sources``,
``hashes``, ``durations``).
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import multiprocessing
import time
from typing import Callable

import numpy as np

from pmx.eval import metrics as M
from pmx.eval.rollout import CpuEvaluator, EvalSettings, bundle_env_config
from pmx.motion.library import clip_hashes
from pmx.rl.bundle import PolicyBundle
from pmx.sim import config as env_config

AGGREGATE_LABEL = "all clips, duration-weighted"


@dataclasses.dataclass(frozen=True)
class ClipTask:
    """One clip of the library."""
    index: int
    name: str
    source: str
    sha256: str
    duration_s: float
    motion: object                 # pmx.motion.Motion at the control rate
    keep_trial: int | None = None  # also return this trial's rollout (videos)
    ground_truth: object = None    # a second motion of the clip to judge against (WMPJPE_gt, FCA_gt)


def ground_truth_motions(library, ground_truth) -> list:
    """For each clip of ``library``, the clip of the same name in the ``ground_truth`` library (e.g.
    ``motions/gt/step.npz`` for ``motions/frappe/step.npz``); a clip without one is an error."""
    by_name = dict(zip(map(str, ground_truth.names), ground_truth.motions))
    missing = [str(n) for n in library.names if str(n) not in by_name]
    if missing:
        raise ValueError(f"no ground-truth clip named {missing} (the ground-truth library has "
                         f"{sorted(by_name)}): clips are matched by name")
    return [by_name[str(n)] for n in library.names]


def clip_tasks(library, keep_first_trial: bool = False, ground_truth=None) -> list[ClipTask]:
    """The library's clips in library order, each, with a ``ground_truth`` library, with its
    ground-truth clip (``ground_truth_motions``)."""
    gts = ground_truth_motions(library, ground_truth) if ground_truth is not None else [None] * library.num_clips
    tasks = []
    for i, (name, motion, source, sha, dur) in enumerate(zip(library.names, library.motions, library.sources,
                                                             library.hashes, np.asarray(library.durations))):
        tasks.append(ClipTask(i, str(name), str(source), str(sha), float(dur), motion,
                              0 if (keep_first_trial and i == 0) else None, gts[i]))
    return tasks


def evaluate_clip(bundle: PolicyBundle, task: ClipTask, settings: EvalSettings, cfg: env_config.EnvConfig,
                  progress: bool = False) -> dict:
    """``CpuEvaluator.evaluate`` of one clip under the run's ``cfg`` plus what identifies it (name,
    source, frames, fps, duration, content hash)."""
    ev = CpuEvaluator(bundle, task.motion, settings, cfg, clip=(*clip_hashes(task.motion), task.name))
    try:
        out = ev.evaluate(progress=progress, keep_trial=task.keep_trial, ground_truth=task.ground_truth)
    except ValueError as e:
        raise ValueError(f"clip {task.name}: {e}") from None
    out.update(name=task.name, source=task.source, frames=int(task.motion.num_frames),
               fps=float(task.motion.fps), duration_s=task.duration_s, sha256=task.sha256)
    return out


_WORKER_BUNDLE: PolicyBundle | None = None


def _init_worker(bundle: PolicyBundle) -> None:
    global _WORKER_BUNDLE
    _WORKER_BUNDLE = bundle


def _worker(task: ClipTask, settings: EvalSettings, cfg: env_config.EnvConfig) -> tuple[int, dict]:
    return task.index, evaluate_clip(_WORKER_BUNDLE, task, settings, cfg, progress=False)


def evaluate_library(bundle: PolicyBundle, library, settings: EvalSettings, jobs: int = 1,
                     trial_progress: bool = False, keep_first_trial: bool = False,
                     report: Callable[[str], None] | None = print, ground_truth=None) -> dict:
    """Evaluate every clip; returns ``{"motions": {source: per-clip result}, "aggregate": {...}}``
    with the per-clip results in library order (``evaluate_clip``) and the duration-weighted
    aggregate (``summary``: ``metrics.duration_weighted``). ``jobs`` > 1 spreads the clips over that
    many spawned processes; ``report`` gets one line per finished clip (None: silent);
    ``trial_progress`` prints every trial (one process only); ``ground_truth`` (a library with the
    same clip names) adds WMPJPE_gt and FCA_gt, the robot judged against those clips. The run's
    ``EnvConfig`` is ``bundle_env_config(bundle)`` (an older bundle: one ``BundleConfigWarning``);
    the result records it (``env_config``) and where it came from (``env_config_source``)."""
    if int(jobs) < 1:
        raise ValueError(f"jobs must be at least 1, got {jobs}")
    tasks = clip_tasks(library, keep_first_trial, ground_truth)
    if not tasks:
        raise ValueError("the motion library has no clips")
    if len({t.source for t in tasks}) != len(tasks):
        raise ValueError(f"the motion library names a source file twice: {[t.source for t in tasks]}")
    cfg, cfg_source = bundle_env_config(bundle)
    results: dict[int, dict] = {}
    t0 = time.perf_counter()

    def done(i: int, out: dict) -> None:
        results[i] = out
        if report is not None:
            s = out["summary"]
            report(f"[pmx.eval] clip {len(results)}/{len(tasks)} {out['name']}: SR {s['SR']:.3f} MC {s['MC']:.3f} "
                   f"({out['frames']} frames; {time.perf_counter() - t0:.1f} s)")

    jobs = min(int(jobs), len(tasks))
    if jobs == 1:
        for task in tasks:
            done(task.index, evaluate_clip(bundle, task, settings, cfg, progress=trial_progress))
    else:
        order = sorted(tasks, key=lambda t: -t.motion.num_frames)   # longest first: the pool ends together
        ctx = multiprocessing.get_context("spawn")                   # no fork of a process running XLA threads
        with concurrent.futures.ProcessPoolExecutor(jobs, mp_context=ctx, initializer=_init_worker,
                                                    initargs=(bundle,)) as pool:
            futures = [pool.submit(_worker, task, settings, cfg) for task in order]
            for fut in concurrent.futures.as_completed(futures):
                done(*fut.result())
    per_clip = [results[t.index] for t in tasks]
    summary = M.duration_weighted([r["summary"] for r in per_clip], [t.duration_s for t in tasks])
    summary["seconds"] = time.perf_counter() - t0
    return {"env_config_source": cfg_source, "env_config": env_config.to_record(cfg),
            "motions": {r["source"]: r for r in per_clip},
            "aggregate": {"label": AGGREGATE_LABEL, "weights": "clip duration (s)", "jobs": jobs,
                          "clips": [r["name"] for r in per_clip], "summary": summary}}
