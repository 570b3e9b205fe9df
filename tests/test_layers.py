"""The package layering of docs/ARCHITECTURE.md, read from the source (ast; nothing is imported).

Floors (single modules and ``pmx.run``) import only floors. The human side (``body``, ``data``,
``estimator``) imports nothing of the robot side (``g1``, ``motion``, ``sim``, ``rl``,
``train_policy``) and the robot side nothing of the human side; ``retarget`` bridges the two and
``eval`` stands on both. Within a side no arrow runs back up. The metrics, motion-capture and video
modules of ``eval`` import none of the MJX stack (``sim``, ``rl``) nor the rest of ``eval``, so the
estimator and the retargeter use them without reaching it. Module-level and in-function imports count alike.
"""

from __future__ import annotations

import ast
from pathlib import Path

PMX = Path(__file__).resolve().parents[1] / "pmx"
FLOORS = {"xp", "rotations", "finite_diff", "pressure", "contact_rule", "resample", "progress", "control_rate",
          "flag_types", "warp_notice", "safe_load", "run"}
HUMAN = {"body": 1, "data": 2, "estimator": 3}
ROBOT = {"g1": 1, "motion": 2, "sim": 3, "rl": 4, "train_policy": 5}
EVAL_LEAVES = {"pmx.eval.metrics", "pmx.eval.mocap", "pmx.eval.video"}


def _module_name(path: Path) -> str:
    parts = path.relative_to(PMX.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _package(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "pmx"


def _is_module(name: str) -> bool:
    path = PMX.parent.joinpath(*name.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out |= {f"{node.module}.{a.name}" if _is_module(f"{node.module}.{a.name}") else node.module
                    for a in node.names}
    return {m for m in out if m.startswith("pmx.")}


def _arrows():
    """(importing module, imported module) for every pmx import inside pmx."""
    return [(_module_name(f), m) for f in sorted(PMX.rglob("*.py")) for m in _imports(f)]


def _allowed(src: str, dst: str) -> bool:
    a, b = _package(src), _package(dst)
    if a == b or a == "pmx":
        return True
    if a in FLOORS:
        return b in FLOORS
    if b in FLOORS:
        return True
    if a in HUMAN:
        return (b in HUMAN and HUMAN[b] < HUMAN[a]) or dst in EVAL_LEAVES
    if a in ROBOT:
        return b in ROBOT and ROBOT[b] < ROBOT[a]
    if a == "retarget":
        return b in HUMAN or b in ROBOT or dst in EVAL_LEAVES
    if a == "eval":
        return b in HUMAN or b in ROBOT
    return False


def test_every_package_has_a_layer():
    packages = {_package(_module_name(f)) for f in PMX.rglob("*.py")} - {"pmx"}
    assert packages <= FLOORS | set(HUMAN) | set(ROBOT) | {"retarget", "eval"}, packages


def test_no_import_runs_up_or_across():
    arrows = _arrows()
    assert len(arrows) > 100          # the walk sees the tree
    bad = sorted(f"{s} -> {d}" for s, d in arrows if not _allowed(s, d))
    assert not bad, "imports against docs/ARCHITECTURE.md's layering:\n" + "\n".join(bad)


def test_eval_leaves_reach_no_mjx_stack():
    for src, dst in _arrows():
        if src in EVAL_LEAVES:
            assert dst in EVAL_LEAVES or _package(dst) not in {"sim", "rl", "train_policy", "eval"}, \
                f"{src} -> {dst}"


def test_the_rule_catches_an_upward_arrow():
    assert not _allowed("pmx.data.contacts", "pmx.motion.contacts")
    assert not _allowed("pmx.motion.build", "pmx.sim.config")
    assert not _allowed("pmx.rotations", "pmx.body.feet")
    assert not _allowed("pmx.estimator.train", "pmx.eval.rollout")
    assert _allowed("pmx.retarget.pipeline", "pmx.data.contacts")
