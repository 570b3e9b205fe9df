"""Environments sharded over two local devices (virtual CPU devices via XLA_FLAGS; a subprocess, the
device count is fixed at start) train like one device: the session's one uninterrupted run
(``uninterrupted_training``, tests/conftest.py). Collected last, so that with two pytest-xdist
workers the other one has made that run by the time this test needs it."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import RECORDING_TRAINER, TRAIN_CLI_ARGS, run_trainer_script


@pytest.mark.slow
@pytest.mark.long   # two trainer subprocesses: `make test-long`, not `make test`
@pytest.mark.timeout(1500)   # two trainer subprocesses of up to 900 s each (each compiles a training iteration)
def test_two_devices_train_like_one(tmp_path, request):
    record = tmp_path / "record"
    proc = run_trainer_script(RECORDING_TRAINER, record, "--out", tmp_path / "two", *TRAIN_CLI_ARGS, devices=2)
    assert proc.returncode == 0, proc.stderr[-3000:]
    # the one-device run only now: if the other worker is still making it, the wait overlaps this run
    _, one_record = request.getfixturevalue("uninterrupted_training")
    for rec, ndev in ((one_record, 1), (record, 2)):
        lines = (rec / "sharding.txt").read_text().splitlines()
        assert len(lines) == 4 and all(line.startswith(f"{ndev} ") for line in lines), lines   # 4 iterations
    assert all("envs" in line for line in lines)     # the env axis really is split over the two devices
    with np.load(one_record / "params.npz") as one, np.load(record / "params.npz") as two:
        assert sorted(one.files) == sorted(two.files) and len(one.files) >= 8   # policy and value layers
        for k in one.files:
            # the same program up to the order of floating-point reductions across devices
            np.testing.assert_allclose(two[k], one[k], atol=2e-3, rtol=1e-3, err_msg=k)
