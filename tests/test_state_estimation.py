"""``--no-state-estimation`` (``EnvConfig.state_estimation``): BeyondMimic's policy observation for a robot
without a base-velocity estimate, chosen on the training command line and recorded where resume and the
evaluators read it. No compilation: the env is built, never stepped."""

from __future__ import annotations

import json
import types

import pytest

from pmx import train_policy as tp
from pmx.motion import default_motion
from pmx.sim import observations
from pmx.sim.tracking_env import TrackingEnv

DROPPED = {"base_lin_vel", "motion_anchor_pos_b"}


class _Stopped(Exception):
    pass


def test_the_flag_picks_the_observation_without_base_velocity_and_anchor_position():
    with_se = tp.configs(tp.parse_args(["--out", "x"]))[0]
    without = tp.configs(tp.parse_args(["--out", "x", "--no-state-estimation"]))[0]
    assert with_se.state_estimation is True and without.state_estimation is False
    motion = default_motion(duration=0.5)
    full = TrackingEnv(motion, with_se).policy_layout()
    slim = TrackingEnv(motion, without).policy_layout()
    # the same terms in the same order less the two, each with its own width: 160 and 154 numbers
    assert [t for t, _, _ in slim] == [t for t, _, _ in full if t not in DROPPED]
    assert full[-1][2] == 160 and slim[-1][2] == 154
    widths = {t: b - a for t, a, b in full}
    assert widths["base_lin_vel"] == widths["motion_anchor_pos_b"] == 3
    assert {t: b - a for t, a, b in slim} == {t: w for t, w in widths.items() if t not in DROPPED}
    assert tuple(t for t, _, _ in slim) == observations.POLICY_TERMS_NO_STATE_ESTIMATION


def test_pbhc_refuses_the_flag_naming_it(capsys):
    with pytest.raises(SystemExit) as e:
        tp.parse_args(["--out", "x", "--policy", "pbhc", "--no-state-estimation"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--no-state-estimation" in err and "pbhc" in err


def test_config_json_records_it_and_resume_refuses_a_change(tmp_path, monkeypatch):
    def stop(*a, **k):
        raise _Stopped
    # config.json is written once the trainer is built (nothing compiled by this stand-in), then the run stops
    monkeypatch.setattr(tp, "Trainer", lambda *a, **k: types.SimpleNamespace(init=lambda: None))
    monkeypatch.setattr(tp, "Checkpointer", stop)
    out = tmp_path / "run"
    with pytest.raises(_Stopped):
        tp.main(["--out", str(out), "--no-state-estimation", "--num-envs", "4", "--num-minibatches", "1"])
    written = json.loads((out / "config.json").read_text())
    assert written["state_estimation"] is False
    changed = dict(written, state_estimation=True)
    assert tp.resume_mismatch(written, changed) == "state_estimation"
    assert tp.resume_mismatch(written, written) is None
    # a config.json from before the flag observed both terms: it resumes as state_estimation=True only
    old = {k: v for k, v in written.items() if k != "state_estimation"}
    assert tp.resume_mismatch(old, changed) is None and tp.resume_mismatch(old, written) == "state_estimation"
