"""The paper's Table 5 (Reference x Control Policy) in one command, every stage skipped when done.

    python -m experiments.table5 --config experiments/table5_cpu.json        # CPU smoke size (minutes)
    python -m experiments.table5 --config experiments/table5_gpu.json --deadline-s 570   # GPU size, rerun to continue
    python -m experiments.table5 --config CFG --only 'd.*' [--out DIR]        # some units only
    python -m experiments.table5 --config CFG --impl warp                      # the policies under MJX-Warp

Stages (``experiments/README.md`` has the sizes and costs; ``experiments.runner`` the skip rules):

a. ``data``: pmx's synthetic MotionPRO-style dataset with occlusion and camera drift
   (``python -m pmx.data synth --default``: 4 subjects x 9 motions, held-out subject S04).
b. ``estimators``: FRAPPE++ full and w/o pressure (``python -m pmx.estimator train --ablation``),
   same data, preset, epochs and seed; then inference on the held-out subject.
c. ``references``: every test-subject motion from three sources, each retargeted to the G1
   (``python -m pmx.retarget``; contacts and o_ref carried): the ground truth (the synthetic human
   motion, the optical-mocap stand-in), the FRAPPE++ full estimate, the w/o-pressure estimate (the
   RGB-only stand-in). ``OUT/motions/<source>/<motion>.npz``: the same clip names in every source;
   ``c.compare``: each estimated reference against the ground truth's before any policy runs
   (``experiments.reference_quality``: WMPJPE, o_ref and contact labels per clip).
d. ``policies``: per source, one BeyondMimic and one PSP policy on that source's clips as a motion
   library (``python -m pmx.train_policy --motion OUT/motions/<source>``), identical settings but the
   policy kind, under the config's physics implementation (``policy.impl``: auto, jax or warp, passed
   as ``--impl``; the runner's ``--impl`` overrides it).
e. ``eval``: CPU MuJoCo from frame 0 (``python -m pmx.eval policy``) against the reference the policy
   was given (the paper's eight metrics), with ``--ground-truth OUT/motions/gt``: WMPJPE against the
   ground-truth robot motion and FCA against the ground truth's mat contact labels.
f. ``table``: ``python -m pmx.eval table --aggregate`` (text, markdown) and ``table.json`` (one entry
   per (reference, policy): metric values, number of trials and clips, the per-clip values).
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

from pmx.eval import table as pmx_table
from pmx.sim.config import IMPL_CHOICES

from experiments import reference_quality
from experiments.estimators import (data_spec, data_unit, estimator_units, has_checkpoint, pred_file, run_name,
                                    test_root)
from experiments.runner import ConfigError, Runner, Unit, load_config, main_wrapper, parser, python

STAGES = ("data", "estimators", "references", "policies", "eval", "table")
LETTER = dict(zip(STAGES, "abcdef"))
SOURCES = ("gt", "full", "no_pressure")   # gt: ground truth; the others: FRAPPE++ ablations
TABLE_COLUMNS = ("SR", "MC", "FCA", "RPE", "RVE", "WMPJPE", "MJAE", "PMPJPE", "WMPJPE_gt", "FCA_gt")

SCHEMA = {
    "out": str,                      # run folder (everything but the table)
    "results": str,                  # where the table's text, markdown and table.json go
    "stages": list,
    "data": {"occlusion": (int, float), "camera_drift": (int, float), "seed": int,
             "test_subject": str, "motions": (str, list)},     # "all" or a list of motion names
    "estimator": {"preset": str, "epochs": int, "seed": int, "max_minutes": (int, float, type(None)),
                  "extra_args": list},
    "labels": {"gt": str, "full": str, "no_pressure": str},
    "policy": {"kinds": list, "num_envs": int, "iterations": int, "checkpoint_every": int, "seed": int,
               "impl": str, "extra_args": list},    # impl: pmx.train_policy --impl (auto, jax, warp)
    "eval": {"trials": int, "seed": int, "jobs": int},
    "notes": str,
}


def test_sequences(data: Path, subject: str, motions) -> list[Path]:
    """The held-out subject's sequence folders (``DATA/<date>/<subject>/<motion>/``), sorted by motion."""
    seqs = sorted(p for p in test_root(data, subject).iterdir() if p.is_dir())
    if not seqs:
        raise FileNotFoundError(f"{test_root(data, subject)}: no sequence of the test subject {subject!r}")
    if motions != "all":
        have = {p.name: p for p in seqs}
        missing = [m for m in motions if m not in have]
        if missing:
            raise ValueError(f"{data}: the test subject {subject} has no motion {missing} (it has {sorted(have)})")
        seqs = [have[m] for m in motions]
    return seqs


def write_table_json(eval_files: list[Path], dest: Path, sources: dict[str, str]) -> dict:
    """``table.json``: one entry per (reference, policy) result of ``pmx.eval policy``: the
    duration-weighted aggregate of each column (``TABLE_COLUMNS``; None where the result has no
    value), the number of trials and clips, and the per-clip values. ``sources`` maps the reference
    label to the source key (gt, full, no_pressure) recorded beside it."""
    entries = []
    for path in eval_files:
        data = json.loads(Path(path).read_text())
        if not isinstance(data.get("motions"), dict) or not data["motions"]:
            raise ValueError(f"{path}: not a `python -m pmx.eval policy` result (no 'motions')")
        clips = list(data["motions"].values())
        agg = data.get("aggregate", {}).get("summary")
        if agg is None:
            if len(clips) != 1:
                raise ValueError(f"{path}: {len(clips)} clips but no aggregate")
            agg = dict(clips[0]["summary"], n_clips=1)
        ref = str(data.get("reference", "reference"))
        entries.append({
            "reference": ref, "source": sources.get(ref), "policy": str(data.get("policy")),
            "n_trials": int(agg.get("n_trials", sum(int(c["summary"]["n_trials"]) for c in clips))),
            "n_clips": int(agg.get("n_clips", len(clips))),
            "trials_per_clip": sorted({int(c["summary"]["n_trials"]) for c in clips}),
            "metrics": {k: agg.get(k) for k in TABLE_COLUMNS},
            "per_clip": {str(c.get("name")): {k: c["summary"].get(k) for k in TABLE_COLUMNS} for c in clips},
            "file": str(path),
        })
    entries.sort(key=lambda e: (e["reference"], e["policy"]))
    out = {"columns": list(TABLE_COLUMNS),
           "notes": "errors divided by MC as in the paper; *_gt: against the ground-truth robot motion "
                    "(WMPJPE) and its mat contact labels (FCA); duration-weighted over the clips",
           "entries": entries}
    dest.parent.mkdir(parents=True, exist_ok=True)
    dest.write_text(json.dumps(out, indent=1) + "\n")
    return out


def more_iterations(have: dict | None, want: dict) -> bool:
    """A policy unit stamped at fewer iterations, its other settings this config's: it continues
    from its checkpoint (``Unit.continues``)."""
    if not have or "policy" not in have:
        return False
    strip = lambda spec: dict(spec, policy=dict(spec["policy"], iterations=None))   # noqa: E731
    return strip(have) == strip(want) and have["policy"].get("iterations", 0) < want["policy"]["iterations"]


def policy_continued(have: dict | None, want: dict) -> bool:
    """An evaluation or table made of policies trained for another number of iterations (or stamped
    before stamps recorded it): redone on the policies as they are now (``Unit.continues``)."""
    if have is None:
        return True
    return (dict(have, policy_iterations=None) == dict(want, policy_iterations=None)
            and have.get("policy_iterations") != want["policy_iterations"])


def build_units(cfg: dict, out: Path, results: Path) -> list[Unit]:
    py = python()
    data = out / "data"
    d, est, pol, ev = cfg["data"], cfg["estimator"], cfg["policy"], cfg["eval"]
    if pol["impl"] not in IMPL_CHOICES:
        raise ConfigError(f"policy.impl must be one of {', '.join(IMPL_CHOICES)}, got {pol['impl']!r}")
    stages = cfg["stages"]
    units: list[Unit] = []

    def add(stage, name, path, commands, **kw):
        if stage in stages:
            units.append(Unit(f"{LETTER[stage]}.{name}", stage, path, commands, **kw))

    if "data" in stages:
        units.append(data_unit(py, data, d, LETTER["data"]))
    est_names = {src: run_name(src, est["seed"]) for src in SOURCES[1:]}   # the sources that are estimates
    if "estimators" in stages:
        for src in SOURCES[1:]:
            units += estimator_units(py, out, data, d, est, src, est["seed"], LETTER["estimators"])
    ref_spec = {"data": data_spec(d), "test_subject": d["test_subject"], "motions": d["motions"], "estimator": est}
    for src in SOURCES:
        mdir = out / "motions" / src

        def ret_cmds(resume, src=src, mdir=mdir):
            cmds = []
            reports = out / "motions" / f"report_{src}"
            reports.mkdir(parents=True, exist_ok=True)
            for seq in test_sequences(data, d["test_subject"], d["motions"]):
                inp = ([seq, "--format", "motionpro"] if src == "gt"
                       else [pred_file(out, data, seq, est_names[src])])
                cmds.append([py, "-m", "pmx.retarget", *inp, "--out", mdir / f"{seq.name}.npz",
                             "--report-json", reports / f"{seq.name}.json"])
            return cmds
        add("references", f"retarget.{src}", mdir, ret_cmds, spec=dict(ref_spec, estimator=None if src == "gt" else est))
    cdir = out / "motions" / "compare"

    def compare_after():
        res = reference_quality.compare(out / "motions", list(SOURCES[1:]), gt=SOURCES[0])
        (cdir / "references.json").write_text(json.dumps(res, indent=1) + "\n")
        (cdir / "references.md").write_text(reference_quality.markdown(res, cfg["labels"]))
        results.mkdir(parents=True, exist_ok=True)
        for name in ("references.json", "references.md"):
            shutil.copyfile(cdir / name, results / name)
    add("references", "compare", cdir, lambda r: [], after=compare_after,
        needs=tuple(f"{LETTER['references']}.retarget.{s}" for s in SOURCES),
        spec=ref_spec)
    for src in SOURCES:
        for kind in pol["kinds"]:
            run = out / "policies" / f"{src}_{kind}"

            port = out / "portable" / f"{src}_{kind}.npz"

            def pol_cmds(resume, src=src, kind=kind, run=run, port=port):
                # the portable state (a few MB, written at the end and on a stop) lets another machine go on
                # where this one stopped: a run folder without checkpoints starts from it if it exists
                port.parent.mkdir(parents=True, exist_ok=True)
                cmd = [py, "-m", "pmx.train_policy", "--motion", out / "motions" / src, "--policy", kind,
                       "--num-envs", pol["num_envs"], "--iterations", pol["iterations"],
                       "--checkpoint-every", pol["checkpoint_every"], "--seed", pol["seed"], "--impl", pol["impl"],
                       "--out", run, "--export-portable", port, *pol["extra_args"]]
                if resume:
                    return [cmd + ["--resume"]]
                return [cmd + (["--resume-portable", port] if port.is_file() else [])]
            add("policies", f"policy.{src}_{kind}", run, pol_cmds, resumable=True, has_checkpoint=has_checkpoint,
                spec={"policy": dict(pol, kinds=None), "kind": kind, "source": src}, continues=more_iterations)
    evals = out / "eval"
    for src in SOURCES:
        for kind in pol["kinds"]:
            dest = evals / f"{src}_{kind}"
            add("eval", f"eval.{src}_{kind}", dest,
                lambda r, src=src, kind=kind, dest=dest: [[
                    py, "-m", "pmx.eval", "policy", "--run", out / "policies" / f"{src}_{kind}",
                    "--motion", out / "motions" / src, "--ground-truth", out / "motions" / "gt",
                    "--trials", ev["trials"], "--seed", ev["seed"], "--jobs", ev["jobs"],
                    "--reference-label", cfg["labels"][src], "--json", dest / "result.json", "--quiet"]],
                spec={"eval": dict(ev, jobs=None), "label": cfg["labels"][src], "policy_iterations": pol["iterations"]},
                continues=policy_continued)
    labels = {cfg["labels"][s]: s for s in SOURCES}

    def table_files() -> list[Path]:
        files = [evals / f"{s}_{k}" / "result.json" for s in SOURCES for k in pol["kinds"]]
        missing = [str(f) for f in files if not f.is_file()]
        if missing:
            raise FileNotFoundError(f"evaluation results missing: {missing} (run stage e first)")
        return files

    def table_after():
        rows = pmx_table.build_rows(table_files(), mode="aggregate")
        tdir = out / "table"
        tdir.mkdir(parents=True, exist_ok=True)
        (tdir / "table.txt").write_text(pmx_table.format_table(rows, "text") + "\n")
        (tdir / "table.md").write_text(pmx_table.format_table(rows, "markdown") + "\n")
        write_table_json(table_files(), tdir / "table.json", labels)
        results.mkdir(parents=True, exist_ok=True)
        for name in ("table.txt", "table.md", "table.json"):
            shutil.copyfile(tdir / name, results / name)
        print((tdir / "table.txt").read_text(), flush=True)
    add("table", "table", out / "table", lambda r: [], after=table_after,
        spec={"policy_iterations": pol["iterations"]}, continues=policy_continued)
    return units


def main(argv=None) -> int:
    p = parser("table5", __doc__, ": 'd.*', eval")
    p.add_argument("--impl", choices=IMPL_CHOICES,
                   help="the policies' physics implementation (pmx.train_policy --impl; default: the config's policy.impl)")
    args = p.parse_args(argv)

    def body():
        cfg = load_config(args.config, SCHEMA, STAGES)
        if args.impl is not None:
            cfg["policy"]["impl"] = args.impl
        out = Path(args.out or cfg["out"])
        results = Path(args.results or cfg["results"])
        runner = Runner("table5", out, deadline_s=args.deadline_s, jobs=args.jobs)
        units = build_units(cfg, out, results)
        print(f"[table5] config {args.config}: {len(units)} units in stages {cfg['stages']} -> {out} "
              f"(table -> {results})", flush=True)
        runner.run(units, args.only)
        return runner
    return main_wrapper("table5", body)


if __name__ == "__main__":
    sys.exit(main())
