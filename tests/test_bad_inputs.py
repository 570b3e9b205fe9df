"""Bad inputs a hostile new user tried (issue 39), each a named error with exit status 2 and no
traceback, or made to work: a bad flag value is tyro's error naming the flag, a bad file one
``error: <file>: <problem>`` line; a training run refused before it starts leaves no run folder.
Nothing here compiles MJX."""

from __future__ import annotations

import gzip
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from test_untrusted_files import assert_named_error, run_cli

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
RESULTS = ROOT / "experiments" / "results" / "psp_vs_beyondmimic_gpu"


def flag_error(rc: int, err: str, flag: str, problem: str) -> None:
    """tyro's error for ``flag``: exit status 2, the flag and the problem in one message (tyro wraps its
    box's lines), no traceback."""
    assert rc == 2 and "Traceback" not in err, err
    assert f"Error parsing {flag}: {problem}" in " ".join(err.split()), err


def one_frame_csv(path) -> Path:
    path.write_text(",".join(["0", "0", "0.8", "0", "0", "0", "1"] + ["0"] * 29) + "\n")
    return path


def bvh_header() -> str:
    text = gzip.open(DATA / "01_01.bvh.gz", "rt").read()
    return text[:text.index("MOTION")]


# ------------------------------------------------------------------------------ flags

@pytest.mark.parametrize("argv, flag", [(["convert", "a.csv", "--out", "b.npz", "--fps", "0"], "--fps"),
                                        (["convert", "a.csv", "--out", "b.npz", "--fps", "-25"], "--fps"),
                                        (["convert", "a.csv", "--out", "b.npz", "--input-fps", "0"], "--input-fps"),
                                        (["default", "--out", "b.npz", "--duration", "nan"], "--duration")])
def test_motion_commands_refuse_rates_that_are_not_positive(argv, flag, capsys):
    from pmx.motion.__main__ import main
    flag_error(*run_cli(main, argv, capsys), flag, "expected a positive number")


@pytest.mark.parametrize("argv, flag, problem", [
    (["--num-envs", "0"], "ppo", "num_envs must be at least 1, got 0 (--num-envs)"),
    (["--num-minibatches", "0"], "ppo", "num_minibatches must be at least 1, got 0 (--num-minibatches)"),
    (["--iterations", "-1"], "--iterations", "expected a positive integer, got '-1'"),
    (["--iterations", "0"], "--iterations", "expected a positive integer, got '0'"),
    (["--checkpoint-every", "0"], "--checkpoint-every", "expected a positive integer"),
    (["--input-fps", "-60"], "--input-fps", "expected a positive number")])
def test_train_policy_refuses_bad_counts_and_leaves_no_run_folder(tmp_path, argv, flag, problem, capsys):
    from pmx.train_policy import main
    flag_error(*run_cli(main, ["--out", tmp_path / "run", *argv], capsys), flag, problem)
    assert not (tmp_path / "run").exists()


def test_a_refused_portable_state_leaves_no_run_folder(tmp_path, capsys):
    from pmx.train_policy import main
    (tmp_path / "state.npz").write_bytes(b"\0garbage" * 40)
    rc, err = run_cli(main, ["--out", tmp_path / "run", "--resume-portable", tmp_path / "state.npz",
                             "--num-envs", "8", "--num-minibatches", "2"], capsys)
    assert_named_error(rc, err, tmp_path / "state.npz", "not a readable portable training state")
    assert not (tmp_path / "run").exists()


# ------------------------------------------------------------------------------ motion files

def test_a_one_frame_csv_is_not_converted(tmp_path, capsys):
    from pmx.motion.__main__ import main
    csv = one_frame_csv(tmp_path / "one.csv")
    rc, err = run_cli(main, ["convert", csv, "--out", tmp_path / "one.npz", "--input-fps", "30"], capsys)
    assert_named_error(rc, err, csv, "motion has 1 frame(s), at least 2 are needed")
    assert not (tmp_path / "one.npz").exists()
    rc, err = run_cli(main, ["convert", tmp_path, "--out", tmp_path / "lib", "--input-fps", "30"], capsys)
    assert rc == 2 and "Traceback" not in err and f"{csv}: motion has 1 frame(s)" in err, err
    assert not (tmp_path / "lib" / "one.npz").exists()


def test_joint_names_that_do_not_name_the_columns_are_refused(tmp_path, capsys):
    from pmx.motion import MotionFileError, default_motion, load_motion
    from pmx.motion.__main__ import main
    path = default_motion(duration=1.0).save(tmp_path / "clip.npz")
    data = dict(np.load(path))
    assert load_motion(path).num_frames == 51   # as written, it loads
    data["joint_names"] = data["joint_names"][::-1]
    np.savez(path, **data)
    with pytest.raises(MotionFileError, match=rf"{path}: joint angles: body '\w+' at frame \d+ is rotated .* "
                                              r"\(wrong joint order or joint_names"):
        load_motion(path)
    assert_named_error(*run_cli(main, ["info", path], capsys), path, "joint angles")


@pytest.mark.parametrize("command", ["pmx.motion", "pmx.data"])
def test_a_video_renamed_npz_is_named(tmp_path, command, capsys):
    main = __import__(f"{command}.__main__", fromlist=["main"]).main
    path = tmp_path / "clip.npz"
    path.write_bytes(b"\x00\x00\x00\x20ftypisom" + bytes(500))
    assert_named_error(*run_cli(main, ["info", path], capsys), path, "not an .npz archive (a zip of .npy arrays)")


# ------------------------------------------------------------------------------ human files

def test_a_bvh_without_frames_is_named(tmp_path, capsys):
    from pmx.data.__main__ import main
    path = tmp_path / "zero.bvh"
    path.write_text(bvh_header() + "MOTION\nFrames: 0\nFrame Time: 0.0083333\n")
    assert_named_error(*run_cli(main, ["info", path], capsys), path, "MOTION has 0 frames")


def test_a_non_human_bvh_names_the_skeletons_pmx_maps(tmp_path, capsys):
    from pmx.retarget.__main__ import main
    path = tmp_path / "crane.bvh"
    text = gzip.open(DATA / "01_01.bvh.gz", "rt").read()
    path.write_text(re.sub(r"(ROOT|JOINT) (\w+)", lambda m: f"{m.group(1)} arm{len(m.group(2))}_{m.start()}", text))
    rc, err = run_cli(main, [path, "--out", tmp_path / "o.npz"], capsys)
    assert_named_error(rc, err, path, "not a human skeleton pmx can map to SMPL", "CMU's", "LAFAN1's")
    assert "skeleton=" not in err


# ------------------------------------------------------------------------------ runs and policies

def test_a_policy_run_given_to_the_estimator_is_named(tmp_path, capsys):
    from pmx.estimator.__main__ import main
    run = tmp_path / "run"
    run.mkdir()
    shutil.copy(RESULTS / "psp" / "config.json", run / "config.json")
    rc, err = run_cli(main, ["infer", "--ckpt", run, "--seq", tmp_path, "--out", tmp_path / "o.npz"], capsys)
    assert_named_error(rc, err, run / "config.json", "a policy run's (python -m pmx.train_policy) config",
                       "python -m pmx.estimator train --out")


def test_a_bundle_with_a_changed_layer_shape_is_named(tmp_path, capsys):
    from pmx.eval.__main__ import main
    from pmx.rl.bundle import load_bundle
    shutil.copytree(RESULTS / "psp" / "policy", tmp_path / "run" / "policy",
                    ignore=shutil.ignore_patterns("*.onnx"))
    arrays = dict(np.load(tmp_path / "run" / "policy" / "policy.npz"))
    assert load_bundle(tmp_path / "run").layers[1][0].shape == (512, 256)
    arrays["layer1/kernel"] = arrays["layer1/kernel"][:-1]
    np.savez(tmp_path / "run" / "policy" / "policy.npz", **arrays)
    with pytest.raises(ValueError, match=r"policy\.npz: layer1/kernel has shape \(511, 256\), but layer0 gives "
                                         r"512 outputs"):
        load_bundle(tmp_path / "run")
    rc, err = run_cli(main, ["policy", "--run", tmp_path / "run", "--motion", DATA / "B_HandsUp_training.npz"],
                      capsys)
    assert_named_error(rc, err, tmp_path / "run" / "policy" / "policy.npz", "layer1/kernel has shape")


def _tiny_onnx() -> bytes:
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper, numpy_helper
    w = numpy_helper.from_array(np.random.default_rng(0).normal(size=(64, 29)).astype(np.float32), "w")
    graph = helper.make_graph([helper.make_node("MatMul", ["obs", "w"], ["actions"])], "policy",
                              [helper.make_tensor_value_info("obs", TensorProto.FLOAT, [1, 64])],
                              [helper.make_tensor_value_info("actions", TensorProto.FLOAT, [1, 29])], [w])
    return onnx.helper.make_model(graph).SerializeToString()


@pytest.mark.parametrize("kind", ["truncated", "video"])
def test_eval_onnx_names_a_file_that_is_no_model(tmp_path, kind, capsys):
    pytest.importorskip("onnxruntime")
    from pmx.eval.__main__ import main
    path = tmp_path / "policy.onnx"
    data = _tiny_onnx()
    path.write_bytes(data[: len(data) // 2] if kind == "truncated" else b"\x00\x00\x00\x20ftypisom" + bytes(500))
    assert_named_error(*run_cli(main, ["onnx", "--onnx", path], capsys), path)
