"""The paper's Table 3 (the FRAPPE++ ablation) in one command, every stage skipped when done.

    python -m experiments.table3 --config experiments/table3_cpu.json      # CPU smoke size
    python -m experiments.table3 --config experiments/table3_gpu.json --deadline-s 570   # rerun to continue

Stages (skip rules: ``experiments.runner``):

a. ``data``: the synthetic dataset with occlusion and camera drift (``python -m pmx.data synth --default``).
b. ``estimators``: one ``python -m pmx.estimator train --ablation A --seed S`` per row of the config's
   ``rows`` (Full, w/o pressure, w/o SPE, w/o TCAM, the FRAPPE baseline; a second seed for Full and
   w/o pressure), same data, preset and epochs; then inference on the held-out subject.
c. ``table``: ``python -m pmx.eval mocap --table all`` over every row (MPJPE, PMPJPE, PVE with
   ``body_model``, Accel, GTraj/WMPJPE, RTE, Jitter, FS, ...): ``table.md`` and ``metrics.json`` (one
   row per ablation and seed), ``runs.json`` (per row: ablation, seed, epochs run, training wall clock,
   last validation MPJPE), and over the seeds of each ablation ``seeds.json`` (per metric: mean, sample
   standard deviation, n, and the value of every seed) and ``table_seeds.md`` (mean +- sd).
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

from experiments.estimators import data_unit, estimator_units, run_name
from experiments.runner import STAMP, ConfigError, Runner, Unit, load_config, main_wrapper, parser, python, stamp_seconds

STAGES = ("data", "estimators", "table")
LETTER = dict(zip(STAGES, "abc"))
ABLATION_LABELS = {"full": "Full Model", "no_pressure": "w/o Pressure", "no_spe": "w/o SPE",
                   "no_tcam": "w/o TCAM", "frappe_baseline": "FRAPPE (baseline)"}

SCHEMA = {
    "out": str, "results": str, "stages": list,
    "data": {"occlusion": (int, float), "camera_drift": (int, float), "seed": int, "test_subject": str},
    "estimator": {"preset": str, "epochs": int, "max_minutes": (int, float, type(None)), "extra_args": list},
    "rows": list,                      # [[ablation, seed], ...]
    "body_model": (str, type(None)),   # SMPL file for PVE, or null
    "notes": str,
}


def check_rows(rows, source: str) -> list[tuple[str, int]]:
    from pmx.estimator.config import ABLATIONS
    out = []
    for r in rows:
        if not (isinstance(r, list) and len(r) == 2 and isinstance(r[0], str) and isinstance(r[1], int)
                and not isinstance(r[1], bool)):
            raise ConfigError(f"{source}: each of rows must be [ablation, seed], got {r!r}")
        if r[0] not in ABLATIONS:
            raise ConfigError(f"{source}: unknown ablation {r[0]!r} in rows (pmx.estimator.config.ABLATIONS: "
                              f"{list(ABLATIONS)})")
        out.append((r[0], r[1]))
    if len(set(out)) != len(out):
        raise ConfigError(f"{source}: a row is listed twice in rows: {rows}")
    return out


def last_val(run: Path) -> dict:
    """The last validation record of an estimator run's ``metrics.jsonl`` (epoch and MPJPE keys)."""
    rec = {}
    path = run / "metrics.jsonl"
    if path.is_file():
        for line in path.read_text().splitlines():
            r = json.loads(line)
            if r.get("kind") == "val":
                rec = r
    return {k: v for k, v in rec.items() if k in ("epoch", "step") or "mpjpe" in k.lower()}


# the columns of table_seeds.md (paper units: mm, Accel mm/frame^2, Jitter 10 m/s^3)
SEED_COLUMNS = ("MPJPE", "PMPJPE", "LPM", "GTraj", "WMPJPE", "RTE", "Jitter", "Accel", "FS")


def row_label(ablation: str, seed: int) -> str:
    return f"{ABLATION_LABELS[ablation]} (seed {seed})"


def seed_summary(metrics: dict, rows: list[tuple[str, int]]) -> dict:
    """Per ablation (in the order of ``rows``), per metric of ``metrics`` (``pmx.eval mocap --json``:
    label -> {"paper_units": {...}}): the mean over its seeds, the sample standard deviation (n - 1;
    0 for one seed), n, and each seed's value. Non-finite values (PVE without a body model) are left
    out of the statistics and counted in ``n_missing``."""
    import numpy as np

    out: dict = {}
    for ab, seed in rows:
        out.setdefault(ab, {"label": ABLATION_LABELS[ab], "seeds": [], "metrics": {}})["seeds"].append(seed)
    for ab, entry in out.items():
        keys = metrics[row_label(ab, entry["seeds"][0])]["paper_units"].keys()
        for k in keys:
            per_seed = {str(sd): metrics[row_label(ab, sd)]["paper_units"][k] for sd in entry["seeds"]}
            vals = np.array([v for v in per_seed.values() if v is not None and np.isfinite(v)], float)
            entry["metrics"][k] = {
                "mean": float(vals.mean()) if len(vals) else None,
                "sd": (float(vals.std(ddof=1)) if len(vals) > 1 else 0.0) if len(vals) else None,
                "n": int(len(vals)), "n_missing": len(per_seed) - int(len(vals)),
                "per_seed": {sd: (None if v is None or not np.isfinite(v) else float(v)) for sd, v in per_seed.items()}}
    return out


def seed_table(summary: dict, columns=SEED_COLUMNS) -> str:
    """``seed_summary`` as a markdown table: mean +- sd (n seeds) per ablation."""
    lines = ["| Model | seeds | " + " | ".join(columns) + " |", "|---|---|" + "---|" * len(columns)]
    for entry in summary.values():
        cells = []
        for c in columns:
            m = entry["metrics"].get(c)
            cells.append("n/a" if m is None or m["mean"] is None else
                         (f"{m['mean']:.1f} +- {m['sd']:.1f}" if m["n"] > 1 else f"{m['mean']:.1f}"))
        lines.append(f"| {entry['label']} | {len(entry['seeds'])} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def build_units(cfg: dict, rows: list[tuple[str, int]], out: Path, results: Path) -> list[Unit]:
    py = python()
    data = out / "data"
    d, est = cfg["data"], cfg["estimator"]
    units: list[Unit] = []
    if "data" in cfg["stages"]:
        units.append(data_unit(py, data, d, LETTER["data"]))
    names = [run_name(ab, seed) for ab, seed in rows]
    if "estimators" in cfg["stages"]:
        for ab, seed in rows:
            units += estimator_units(py, out, data, d, est, ab, seed, LETTER["estimators"])

    tdir = out / "table"

    def table_cmds(resume):
        cmd = [py, "-m", "pmx.eval", "mocap", "--gt", data, "--table", "all", "--json", tdir / "metrics.json"]
        for (ab, seed), name in zip(rows, names):
            cmd += ["--pred", out / "pred" / name, "--label", row_label(ab, seed)]
        if cfg["body_model"]:
            cmd += ["--body-model", cfg["body_model"]]
        return [cmd]

    def table_after():
        log = (out / "logs" / "c.table.log").read_text()
        (tdir / "table.md").write_text(log.split("\n", 1)[1])   # the command's output (the log's first line is the command)
        runs = {}
        for (ab, seed), name in zip(rows, names):
            run = out / "estimators" / name
            runs[name] = {"ablation": ab, "seed": seed, "epochs": cfg["estimator"]["epochs"],
                          "preset": cfg["estimator"]["preset"],
                          "train_wall_s_last_invocation": stamp_seconds(run), "last_val": last_val(run)}
        (tdir / "runs.json").write_text(json.dumps(runs, indent=1) + "\n")
        summary = seed_summary(json.loads((tdir / "metrics.json").read_text()), rows)
        (tdir / "seeds.json").write_text(json.dumps(summary, indent=1) + "\n")
        (tdir / "table_seeds.md").write_text(
            "Mean +- sample standard deviation over seeds (Jitter 10 m/s^3, Accel mm/frame^2, others mm)\n\n"
            + seed_table(summary))
        results.mkdir(parents=True, exist_ok=True)
        for f in ("table.md", "metrics.json", "runs.json", "seeds.json", "table_seeds.md"):
            shutil.copyfile(tdir / f, results / f)
        print((tdir / "table.md").read_text() + "\n" + (tdir / "table_seeds.md").read_text(), flush=True)
    if "table" in cfg["stages"]:
        units.append(Unit(f"{LETTER['table']}.table", "table", tdir, table_cmds, after=table_after,
                          spec={"rows": rows, "estimator": est, "body_model": cfg["body_model"]}))
    return units


def rows_done(rows: list[tuple[str, int]], out: Path) -> list[tuple[str, int]]:
    """The rows whose estimator and inference units are stamped done in ``out`` (the runner's
    completion stamps), in the config's order."""
    return [(ab, seed) for ab, seed in rows
            if (out / "estimators" / run_name(ab, seed) / STAMP).is_file()
            and (out / "pred" / run_name(ab, seed) / STAMP).is_file()]


def main(argv=None) -> int:
    p = parser("table3", __doc__)
    p.add_argument("--done-rows", action="store_true",
                   help="the table of the rows trained so far: drop the config's rows whose estimator or "
                        "inference is not done (a long table made over several sessions); they are listed")
    args = p.parse_args(argv)

    def body():
        cfg = load_config(args.config, SCHEMA, STAGES)
        rows = check_rows(cfg["rows"], args.config)
        out = Path(args.out or cfg["out"])
        if args.done_rows:
            done = rows_done(rows, out)
            left = [run_name(*r) for r in rows if r not in done]
            if not done:
                raise ConfigError(f"{args.config}: --done-rows: no row is done in {out}")
            print(f"[table3] --done-rows: {len(done)} of {len(rows)} rows done; left out: {left or 'none'}", flush=True)
            rows = done
        runner = Runner("table3", out, deadline_s=args.deadline_s, jobs=args.jobs)
        units = build_units(cfg, rows, out, Path(args.results or cfg["results"]))
        print(f"[table3] config {args.config}: {len(rows)} rows, {len(units)} units -> {out}", flush=True)
        runner.run(units, args.only)
        return runner
    return main_wrapper("table3", body)


if __name__ == "__main__":
    sys.exit(main())
