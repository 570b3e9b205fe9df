"""The CPU-side parts of mjlab's throughput benchmark (bench/mjlab_throughput.py, issue 34): the rates, the
clip check on pmx's npz of B_HandsUp, the two stacks' table, the stand-ins bench/pack_mjlab_site.sh packs,
and bench.env_throughput's warm-up. Neither mjlab nor torch is needed; the measurement itself runs on the
GPU machine (bench/gpu_run.sh bench-mjlab)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bench import mjlab_standins
from bench import mjlab_throughput as mb

DATA = Path(__file__).parent / "data"


def test_rates_are_worlds_times_steps_over_seconds_and_physics_is_that_times_decimation():
    r = mb.rates(4096, 200, 4, env_s=2.0, raw_s=0.5)
    assert r == {"env_steps_per_s": 409_600.0, "physics_steps_per_s": 1_638_400.0,
                 "raw_env_steps_per_s": 1_638_400.0, "raw_physics_steps_per_s": 6_553_600.0}
    assert mb.rates(8, 10, 4, env_s=4.0) == {"env_steps_per_s": 20.0, "physics_steps_per_s": 80.0}


@pytest.fixture(scope="module")
def hands_up(tmp_path_factory):
    """pmx's npz of tests/data/B_HandsUp.csv at 50 fps: the clip bench/gpu_run.sh bench-mjlab gives both stacks."""
    from pmx.motion import load_motion

    path = tmp_path_factory.mktemp("clip") / "B_HandsUp.npz"
    load_motion(DATA / "B_HandsUp.csv", fps=60, target_fps=50).save(path)
    with np.load(path) as f:
        return {k: f[k] for k in f.files}


def test_pmx_npz_is_a_clip_mjlab_reads(hands_up):
    from pmx.g1 import constants as g1

    clip = mb.clip_summary(hands_up, fps=50.0)
    assert clip["frames"] == 368 and clip["fps"] == 50.0
    assert clip["body_names"] == list(g1.BODY_NAMES) and clip["joint_names"] == list(g1.JOINT_NAMES)
    # mjlab 1.6.0's G1 (its robot entity's body_names / joint_names, read on the CPU) has pmx's order
    mb.check_names(clip, g1.BODY_NAMES, g1.JOINT_NAMES)
    with pytest.raises(ValueError, match="body_names are not in mjlab's order"):
        mb.check_names(clip, g1.BODY_NAMES[::-1], g1.JOINT_NAMES)


def test_clip_check_names_what_is_off(hands_up):
    with pytest.raises(ValueError, match="lacks body_ang_vel_w"):
        mb.clip_summary({k: v for k, v in hands_up.items() if k != "body_ang_vel_w"})
    with pytest.raises(ValueError, match=r"body_pos_w has shape \(368, 29, 3\)"):
        mb.clip_summary(dict(hands_up, body_pos_w=hands_up["body_pos_w"][:, 1:]))
    with pytest.raises(ValueError, match="not unit quaternions"):
        mb.clip_summary(dict(hands_up, body_quat_w=2 * hands_up["body_quat_w"]))
    with pytest.raises(ValueError, match="at 50 fps, mjlab's env steps at 60 Hz.*--fps 60"):
        mb.clip_summary(hands_up, fps=60.0)
    bare = {k: hands_up[k] for k in mb.MOTION_KEYS}   # a BeyondMimic file: no fps, no names
    assert mb.clip_summary(bare, fps=50.0) == {"frames": 368, "fps": 50.0, "body_names": None, "joint_names": None}


PMX = {"device": "NVIDIA H100", "jax": "0.11.2", "substeps": 4,
       "protocol": {"steps": 200, "warmup": 50, "actions": "zero"},
       "sim": {"timestep": 0.005, "iterations": 3, "ls_iterations": 5},
       "rows": [{"envs": 4096, "impl": "warp", "env_steps_per_s": 500_000.0, "raw_env_steps_per_s": 800_000.0,
                 "done_fraction": 0.03},
                {"envs": 8192, "impl": "warp", "env_steps_per_s": 700_000.0, "done_fraction": 0.03}]}
MJLAB = {"device": "NVIDIA H100", "versions": {"mjlab": "1.6.0"}, "protocol": {"steps": 200, "warmup": 50},
         "sim": {"timestep": 0.005, "iterations": 10, "ls_iterations": 20, "decimation": 4},
         "rows": [{"envs": 4096, "decimation": 4, "env_steps_per_s": 250_000.0, "raw_env_steps_per_s": 400_000.0,
                   "done_fraction": 0.01},
                  {"envs": 8192, "error": "OutOfMemoryError: CUDA out of memory"}]}


def test_compare_gives_both_stacks_rates_and_pmx_over_mjlab():
    both = mb.compare(PMX, MJLAB)
    assert [(r["envs"], r["stack"]) for r in both["rows"]] == [(4096, "pmx"), (4096, "mjlab"), (8192, "pmx"),
                                                               (8192, "mjlab")]
    p4, m4, p8, m8 = both["rows"]
    assert p4["physics_steps_per_s"] == 2_000_000.0 and p4["raw_physics_steps_per_s"] == 3_200_000.0
    assert m4["physics_steps_per_s"] == 1_000_000.0 and m4["raw_physics_steps_per_s"] == 1_600_000.0
    assert "raw_env_steps_per_s" not in p8 and m8 == {"stack": "mjlab", "envs": 8192,
                                                      "error": "OutOfMemoryError: CUDA out of memory"}
    assert both["pmx_over_mjlab"] == [{"envs": 4096, "env_steps_per_s": 2.0, "physics_steps_per_s": 2.0,
                                       "raw_env_steps_per_s": 2.0, "raw_physics_steps_per_s": 2.0}]
    assert both["sim"]["mjlab"]["iterations"] == 10 and both["versions"]["mjlab"]["mjlab"] == "1.6.0"
    json.dumps(both)
    table = mb.format_table(both)
    assert "  4096 |   pmx |     500,000 |       2,000,000 |         800,000 |        3,200,000 | 0.030" in table
    assert "  8192 |   pmx |     700,000 |       2,800,000 |             n/a |              n/a | 0.030" in table
    assert "  8192 | mjlab | error: OutOfMemoryError" in table
    assert "  4096   pmx / mjlab: env 2.000, raw physics 2.000" in table


def test_compare_command_writes_the_table_and_json(tmp_path, capsys):
    (tmp_path / "p.json").write_text(json.dumps(PMX))
    (tmp_path / "m.json").write_text(json.dumps(MJLAB))
    assert mb.main(["compare", str(tmp_path / "p.json"), str(tmp_path / "m.json"),
                    "--json", str(tmp_path / "both.json")]) == 0
    assert "pmx / mjlab: env 2.000" in capsys.readouterr().out
    assert json.loads((tmp_path / "both.json").read_text())["pmx_over_mjlab"][0]["envs"] == 4096


STANDIN_PROBE = """
import abc, importlib
import viser, viser.transforms as vtf, mjviser.conversions, wandb, tensordict
from rsl_rl.runners import OnPolicyRunner
from rsl_rl.env.vec_env import VecEnv
import imageio_ffmpeg, mediapy, _mjlab_standin
mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())        # what mjlab/__init__.py does
class Viewer(abc.ABC):
    @abc.abstractmethod
    def show(self): ...
class Scene(mjviser.ViserMujocoScene, Viewer): pass          # mixed with an abstract class, as mjlab's viewer
class Runner(OnPolicyRunner): pass
annotation = viser.GuiHandle | None
print(vtf.SO3.from_x.__qualname__)
try:
    Runner()
except _mjlab_standin.StandinError as e:
    print(e)
try:
    importlib.import_module("numpy_is_not_a_standin.x")
except ModuleNotFoundError:
    print("others untouched")
"""


def test_standins_import_subclass_and_refuse_to_run(tmp_path):
    assert mjlab_standins.write(tmp_path) == list(mjlab_standins.STANDINS)
    out = subprocess.run([sys.executable, "-c", STANDIN_PROBE], capture_output=True, text=True, check=True,
                         cwd=tmp_path, env={"PYTHONPATH": str(tmp_path)}).stdout.splitlines()
    assert out == ["SO3.from_x",
                   "rsl_rl.runners.OnPolicyRunner is a stand-in (bench/mjlab_standins.py): "
                   "install the real package to use it",
                   "others untouched"]


def test_env_throughput_warms_up_with_one_program_in_chunks():
    import jax.numpy as jnp

    from bench import env_throughput as et

    lengths = []

    def run_for(length):
        lengths.append(length)
        return lambda x, total: ((x + length, total + length), x)   # (the carry, what a step reports)

    compile_s, run_s, kept, out = et._rollouts(run_for, lambda o: o[0], lambda o: float(o[1]), 200, 50,
                                               (jnp.float32(0), 0))
    assert lengths == [50] and kept == [50.0, 100.0, 150.0, 200.0] and out[0] == (250, 250)
    assert compile_s >= 0 and run_s >= 0
    lengths.clear()
    _, _, kept, out = et._rollouts(run_for, lambda o: o[0], lambda o: float(o[1]), 20, 0, (jnp.float32(0), 0))
    assert lengths == [20] and kept == [0.0] and out[0] == (20, 20)   # no warm-up: both calls from the start
