"""The units both tables share: the synthetic dataset and one FRAPPE++ training with its inference on
the held-out subject. ``experiments.table3`` makes one per row; ``experiments.table5`` the two whose
estimates it retargets (full and w/o pressure). Same names, folders and specs in both, so the two
runners given one ``out`` folder make each of them once (``experiments/README.md``):

    OUT/data/                         python -m pmx.data synth --default
    OUT/estimators/<ablation>_s<seed>/    python -m pmx.estimator train   (resumable)
    OUT/pred/<ablation>_s<seed>/<date>/<subject>/<motion>.npz     python -m pmx.estimator infer
"""

from __future__ import annotations

from pathlib import Path

from experiments.runner import Unit


def has_checkpoint(out: Path) -> bool:
    return (out / "checkpoints").is_dir() and any((out / "checkpoints").iterdir())


def data_spec(d: dict) -> dict:
    """What the dataset depends on (the test subject does not change it)."""
    return {"occlusion": d["occlusion"], "camera_drift": d["camera_drift"], "seed": d["seed"]}


def data_unit(py: str, data: Path, d: dict, letter: str = "a") -> Unit:
    return Unit(f"{letter}.data", "data", data,
                lambda r: [[py, "-m", "pmx.data", "synth", "--default", "--out", data, "--occlusion",
                            d["occlusion"], "--camera-drift", d["camera_drift"], "--seed", d["seed"]]],
                spec=data_spec(d))


def test_root(data: Path, subject: str) -> Path:
    """``DATA/<date>/<subject>``: the held-out subject's folder of sequences."""
    roots = sorted(p for p in Path(data).glob(f"*/{subject}") if p.is_dir())
    if len(roots) != 1:
        raise FileNotFoundError(f"{data}: expected one {subject} folder (DATA/<date>/{subject}/), found "
                                f"{[str(r) for r in roots]}")
    return roots[0]


def run_name(ablation: str, seed: int) -> str:
    return f"{ablation}_s{seed}"


def pred_file(out: Path, data: Path, seq: Path, name: str) -> Path:
    """The estimate of the test sequence ``seq`` (a ``DATA/<date>/<subject>/<motion>`` folder) by ``name``."""
    return Path(out) / "pred" / name / (str(Path(seq).relative_to(data)) + ".npz")


def estimator_units(py: str, out: Path, data: Path, d: dict, est: dict, ablation: str, seed: int,
                    letter: str = "b") -> list[Unit]:
    """Training (resumable from its checkpoints) and inference on the held-out subject ``d["test_subject"]``."""
    name = run_name(ablation, seed)
    run, pred = out / "estimators" / name, out / "pred" / name
    spec = {"data": data_spec(d), "preset": est["preset"], "epochs": est["epochs"], "ablation": ablation,
            "seed": seed, "max_minutes": est["max_minutes"], "extra_args": list(est["extra_args"])}

    def train(resume):
        cmd = [py, "-m", "pmx.estimator", "train", "--data", data, "--out", run, "--config", est["preset"],
               "--ablation", ablation, "--epochs", est["epochs"], "--seed", seed, *est["extra_args"]]
        if est["max_minutes"] is not None:
            cmd += ["--max-minutes", est["max_minutes"]]
        return [cmd + (["--resume"] if resume else [])]

    def infer(resume):
        root = test_root(data, d["test_subject"])
        return [[py, "-m", "pmx.estimator", "infer", "--ckpt", run, "--seq", root,
                 "--out", pred / root.relative_to(data)]]
    return [Unit(f"{letter}.estimator.{name}", "estimators", run, train, resumable=True,
                 has_checkpoint=has_checkpoint, spec=spec),
            Unit(f"{letter}.infer.{name}", "estimators", pred, infer, spec=dict(spec, test_subject=d["test_subject"]),
                 needs=(f"{letter}.estimator.{name}",))]
