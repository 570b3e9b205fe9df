"""Values the docs and the README restate, against their owners: each number is read from the
Markdown (its table cell or its sentence) and compared with the dataclass field, constant or Makefile
line it restates, so a changed default that a page still quotes fails here. Parsing only."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest

from pmx.control_rate import CTRL_DT
from pmx.rl.curriculum import CurriculumConfig
from pmx.rl.ppo_config import PPOConfig
from pmx.sim import config

ROOT = Path(__file__).resolve().parents[1]
NUMBER = r"-?\d+(?:\.\d+)?(?:e-?\d+)?"


def _doc(name: str) -> str:
    return (ROOT / name).read_text()


def _table(text: str, header: str) -> dict[str, list[str]]:
    """The rows of the Markdown table whose header row starts with ``header``: first cell (backticks
    stripped) -> the other cells."""
    lines = [line.strip() for line in text.splitlines()]   # a table may be indented under a list item
    start = next(i for i, line in enumerate(lines) if line.startswith(header))
    rows = {}
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip()[1:-1])]   # "\|" is a pipe inside a cell
        rows[cells[0].strip("`")] = cells[1:]
    return rows


def _numbers(cell: str) -> list[float]:
    return [float(x) for x in re.findall(NUMBER, cell)]


def _sentence_value(text: str, pattern: str) -> float:
    """The number that ``pattern`` (a regex with one group) captures in ``text``; exactly one match."""
    found = re.findall(pattern, text)
    assert len(found) == 1, (pattern, found)
    return float(found[0])


def _makefile_recipe(target: str) -> str:
    """The recipe of ``target`` in the Makefile, continuation lines joined, with ``TEST_JOBS`` filled in."""
    make = _doc("Makefile")
    jobs = re.search(r"^TEST_JOBS \?= (\d+)$", make, re.M).group(1)
    recipe = re.search(rf"^{re.escape(target)}:[^\n]*\n((?:\t[^\n]*\n)+)", make, re.M).group(1)
    return " ".join(recipe.replace("\\\n", " ").split()).replace("$(TEST_JOBS)", jobs)


# ------------------------------------------------------------------------------ docs/environment.md
def test_environment_reward_table_is_reward_config():
    rewards = config.RewardConfig()
    rows = _table(_doc("docs/environment.md"), "| term | weight | std |")
    assert set(rows) == set(rewards.weights), set(rows) ^ set(rewards.weights)
    for name, (weight, std, _) in rows.items():
        w = _numbers(weight)
        assert w[0] == rewards.weights[name], name
        if name == "foot_pressure_offset":   # "0.0 (BeyondMimic), 0.5 (`psp()` ...)"
            assert w[1] == config.PressureRewardConfig.weight == config.psp().rewards.weights[name]
        assert (_numbers(std) or [None])[0] == rewards.stds.get(name), name
    text = _doc("docs/environment.md")
    assert re.search(r"`psp\(weight=(\S+), std=(\S+)\)`", text).groups() == (
        str(config.PressureRewardConfig.weight), str(config.PressureRewardConfig.std))
    assert _sentence_value(text, r"control dt of (\S+) s \(`scale_by_dt`\)") == CTRL_DT


@pytest.mark.parametrize("page, header, name_col, noise_col", [
    ("docs/environment.md", "| # | term | size |", 0, 4), ("docs/observation.md", "| # | slice | pmx term |", 1, 5)])
def test_observation_noise_widths_are_noise_config(page, header, name_col, noise_col):
    noise = config.NoiseConfig()
    rows = _table(_doc(page), header)
    checked = 0
    for cells in rows.values():
        name, cell = cells[name_col].strip("`"), cells[noise_col]
        owner = getattr(noise, name, None)
        if owner is None:
            assert cell in ("", "-", "none"), (page, name, cell)
        else:
            assert _numbers(cell) == [owner], (page, name, cell)
            checked += 1
    assert checked == len(dataclasses.fields(noise)) - 1   # every width (all fields but `enabled`)


def test_environment_terminations_resets_and_randomisation():
    text = _doc("docs/environment.md")
    term, reset, rand, sampling = (config.TerminationConfig(), config.ResetConfig(), config.RandomizationConfig(),
                                   config.SamplingConfig())
    rows = _table(text, "| term | condition |")
    assert _numbers(rows["anchor_height"][0])[-1] == term.anchor_height
    assert _numbers(rows["anchor_orientation"][0])[-1] == term.anchor_gravity_z
    assert _numbers(rows["end_effector_height"][0])[-1] == term.end_effector_height
    assert _sentence_value(text, r"after (\S+) s\s+\(\d+ control steps\)") == term.episode_length_s
    assert _sentence_value(text, r"s\s+\((\d+) control steps\)") == round(term.episode_length_s / CTRL_DT)
    # the reset noise, in ResetConfig's field order
    bullet = re.search(r"plus uniform noise \(`ResetConfig`\):(.*?)\n\* ", text, re.S).group(1)
    assert [float(x) for x in re.findall(rf"±({NUMBER})", bullet)] == [
        getattr(reset, f.name) for f in dataclasses.fields(reset)]
    assert re.search(r"contact pair, U\((\S+), (\S+)\);", text).groups() == tuple(map(str, rand.friction))
    assert _numbers(re.search(r"CoM offset, ±\(([^)]*)\)", text).group(1)) == list(rand.torso_com_offset)
    assert _sentence_value(text, r"default joint offsets of ±(\S+) rad") == rand.joint_default_offset
    assert tuple(map(float, re.search(r"Pushes every (\S+)-(\S+) s", text).groups())) == rand.push_interval_s
    assert _numbers(re.search(r"linear ±\(([^)]*)\) m/s", text).group(1)) == list(rand.push_lin_vel)
    assert _numbers(re.search(r"angular\s+±\(([^)]*)\) rad/s", text).group(1)) == list(rand.push_ang_vel)
    for name in ("uniform_ratio", "kernel_lambda", "kernel_size", "ema_alpha"):
        assert _sentence_value(text, rf"`{name} = ({NUMBER})`") == getattr(sampling, name), name
    assert _sentence_value(text, r"⌊T / (\d+)⌋ \+ 1 bins") == sampling.bin_seconds / CTRL_DT


def test_the_mjx_warp_table_is_the_committed_probe_output():
    """docs/environment.md's MJX-JAX against MJX-Warp rows are the probe's committed JSON, rounded."""
    import json
    probe = ROOT / "experiments/results/warp_cpu_probe"
    raw, env = ({(r["envs"], r["impl"]): r for r in json.loads((probe / f).read_text())["rows"]}
                for f in ("raw.json", "env.json"))
    rows = _table(_doc("docs/environment.md"), "| worlds | raw physics steps/s, jax / warp |")
    assert sorted(rows) == sorted({str(n) for n, _ in raw}) == sorted({str(n) for n, _ in env})
    for worlds, (physics, full, compile_s) in rows.items():
        n = int(worlds)
        assert [float(x.replace(",", "")) for x in physics.split(" / ")] == [
            round(raw[n, i]["physics_steps_per_s"]) for i in ("jax", "warp")], worlds
        assert [float(x.replace(",", "")) for x in full.split(" / ")] == [
            round(env[n, i]["env_steps_per_s"]) for i in ("jax", "warp")], worlds
        assert _numbers(compile_s) == [round(env[n, i]["compile_s"], 1) for i in ("jax", "warp")], worlds


# ------------------------------------------------------------------------------ docs/training.md
def test_training_ppo_settings_and_curriculum_defaults():
    text = _doc("docs/training.md")
    ppo, cur = PPOConfig(), CurriculumConfig()
    rows = _table(text, "| setting | value |")
    assert _numbers(rows["discount γ"][0]) == [ppo.discounting]
    assert _numbers(rows["GAE λ"][0]) == [ppo.gae_lambda]
    assert _numbers(rows["clip"][0]) == [ppo.clipping_epsilon, ppo.clipping_epsilon_value]
    assert _numbers(rows["entropy cost"][0]) == [ppo.entropy_cost]
    assert _numbers(rows["value coefficient"][0]) == [ppo.vf_coefficient]
    assert _numbers(rows["Adam learning rate"][0]) == [ppo.learning_rate]
    assert _numbers(rows["gradient-norm clip"][0]) == [ppo.max_grad_norm]
    assert rows["advantage normalisation"][0] == ("yes" if ppo.normalize_advantage else "no")
    assert f'`PPOConfig.kernel_init="{ppo.kernel_init}"`' in rows["kernel initialisation"][0]
    assert _sentence_value(text, r"KL-adaptive with a target of (\S+)\.") == ppo.desired_kl
    assert tuple(map(float, re.search(r"within \[(\S+), (\S+)\]\.", text).groups())) == ppo.lr_bounds
    sizes = re.search(r"ELU MLPs of ([\d-]+) units", text).group(1)
    assert tuple(map(int, sizes.split("-"))) == ppo.policy_hidden == ppo.value_hidden and ppo.activation == "elu"
    assert _sentence_value(text, r"state-independent std, initialised at (\S+)\.") == ppo.init_noise_std
    assert _sentence_value(text, r"default `--switch-threshold (\S+)`") == cur.switch_threshold
    assert _sentence_value(text, r"so `--kappa (\S+)` is a") == cur.kappa
    assert re.search(r'default metric \(`switch_metric = "(\w+)"`\)', text).group(1) == cur.switch_metric


def test_training_names_the_resume_keys():
    """The entries --resume and --resume-portable compare, as docs/training.md lists them."""
    from pmx.train_policy import LEGACY_CONFIG, PORTABLE_RESUME_KEYS, RESUME_KEYS
    text = " ".join(_doc("docs/training.md").split())
    listed = re.search(r"differs from the run's `config.json`: (.*?); the motion library is compared", text).group(1)
    assert re.findall(r"`(\w+)`", re.sub(r"\([^()]*\)", "", listed)) == list(RESUME_KEYS)
    portable = re.search(r"PORTABLE_RESUME_KEYS`, `--resume`'s keys but (.*?), against the exported run's", text).group(1)
    but, kept = portable.split(":", 1)
    assert re.findall(r"`(\w+)`", re.sub(r"\([^()]*\)", "", kept)) == list(PORTABLE_RESUME_KEYS)
    assert set(re.findall(r"`(\w+)`", but)) == set(RESUME_KEYS) - set(PORTABLE_RESUME_KEYS)
    legacy = re.search(r"\(`LEGACY_CONFIG`: (.*?)\)", text).group(1)
    assert len(legacy.split(", ")) == len(LEGACY_CONFIG)   # one phrase per entry


def test_make_train_policy_as_the_docs_quote_it():
    """The Makefile owns ``make train-policy``'s flags; the pages that quote its size read the same."""
    recipe = _makefile_recipe("train-policy")
    envs = int(re.search(r"--num-envs (\d+)", recipe).group(1))
    iterations = int(re.search(r"--iterations (\d+)", recipe).group(1))
    assert "--unroll-length" not in recipe and "--policy psp" in recipe
    m = re.search(r"`make train-policy` \((\d+) worlds, (\d+) iterations of (\d+) steps\)", _doc("docs/training.md"))
    assert tuple(map(int, m.groups())) == (envs, iterations, PPOConfig.unroll_length)
    assert _sentence_value(_doc("docs/installation.md"), r"at its\s+CPU-sized (\d+) worlds") == envs
    assert "--num-envs" not in _doc("README.md").split("## What pmx is")[0]   # the README points at the Makefile


# ------------------------------------------------------------------------------ docs/testing.md, videos
def test_the_test_targets_as_docs_testing_quotes_them():
    text = _doc("docs/testing.md")
    quoted = re.search(r"`make test` runs `([^`]*)`", text).group(1)
    assert _makefile_recipe("test") == "$(PYTHON) -m " + quoted
    quoted_long = re.search(r"`make test-long` runs `([^`]*)`", text).group(1)
    assert _makefile_recipe("test-long") == "$(PYTHON) -m " + quoted_long
    assert "-m warp" in _makefile_recipe("test-warp")
    assert '-m "not slow and not warp and not long"' in _makefile_recipe("test-fast")
    # every test runs in CI: make test and make test-long split the suite by the `long` marker, and CI runs
    # both and the warp tests
    assert '"not warp and not long"' in quoted and '"long and not warp"' in quoted_long
    ci = _doc(".ci/run")
    assert all(re.search(rf"^make {t}(\s|$)", ci, re.M) for t in ("test", "test-long", "test-warp"))


def test_the_video_stride_the_docs_quote():
    from pmx.eval.video import VIDEO_STRIDE
    assert _sentence_value(_doc("docs/retarget.md"), r"`--video-stride n`, default (\d+)") == VIDEO_STRIDE
    assert _sentence_value(_doc("docs/evaluation.md"), r"\(`--video-stride (\d+)`, a \d+ fps video\)") == VIDEO_STRIDE
    assert _sentence_value(_doc("docs/evaluation.md"), r"`--video-stride \d+`, a (\d+) fps video") == \
        1 / CTRL_DT / VIDEO_STRIDE


def test_the_estimator_figure_is_the_committed_runs():
    """The README's CPU estimator figure and docs/estimator.md's seed rows are the held-out metrics the
    committed runs of ``make train-estimator`` logged (``experiments/results/train_estimator_cpu``)."""
    import json
    runs = ROOT / "experiments/results/train_estimator_cpu"
    mm = {}
    for seed in (0, 1):
        last = [json.loads(line) for line in (runs / f"seed{seed}/metrics.jsonl").read_text().splitlines()][-1]
        mm[seed] = {k: round(1000 * last[f"test/{k}"], 1) for k in ("MPJPE", "PMPJPE", "GTraj", "WMPJPE", "RTE")}
        assert json.loads((runs / f"seed{seed}/config.json").read_text())["data"]["seed"] == seed
    rows = _table(_doc("docs/estimator.md"), "| run | held-out MPJPE |")
    for seed in (0, 1):
        assert _numbers(" ".join(rows[f"seed {seed}"])) == list(mm[seed].values()), seed
    mean = round((mm[0]["MPJPE"] + mm[1]["MPJPE"]) / 2, 1)
    readme = " ".join(_doc("README.md").split())
    m = re.search(r"`make train-estimator` reaches (\S+) mm held-out MPJPE .*? seeds (\S+) mm apart \((\S+), (\S+) mm;", readme)
    assert tuple(map(float, m.groups())) == (mean, round(abs(mm[0]["MPJPE"] - mm[1]["MPJPE"]), 1),
                                             mm[0]["MPJPE"], mm[1]["MPJPE"])
