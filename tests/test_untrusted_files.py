"""No code runs from a data file (issue 39; docs/untrusted_files.md): crafted files whose unpickling
would call ``builtins.exec`` (which writes a marker file) are refused by every loader and every
command that reads them, with an error naming the file, and the marker never appears. The
payload itself is live (``test_the_payload_runs_when_unpickled_plainly``), so its absence means
the loader refused it. The legitimate pickles pmx reads (MotionPRO's ``smpl.npy``, SMPL ``.pkl``
files, tests/test_body.py) still load."""

from __future__ import annotations

import collections
import io
import pickle

import numpy as np
import pytest

from pmx import safe_load
from pmx.body.model import BodyModel
from pmx.data import amass, motionpro
from pmx.data.load import load_human, save_human
from pmx.data.simple_motions import simple_motion
from test_data import write_small


class Exec:
    """Unpickled, it calls ``exec``, which writes ``marker``: the attack of issue 39."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return exec, (f"open({self.marker!r}, 'w').write('ran')",)


def global_call(module: str, name: str, arg: str) -> bytes:
    """A protocol-0 pickle calling ``module.name(arg)``, written by hand (no such object needed)."""
    return f"c{module}\n{name}\n(S{arg!r}\ntR.".encode()


@pytest.fixture
def marker(tmp_path):
    path = tmp_path / "MARKER"
    yield path
    assert not path.exists(), "a data file ran code"


def run_cli(main, argv, capsys) -> tuple[int, str]:
    """``main(argv)``'s exit status and stderr (a parse error's SystemExit counts as its status)."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as e:
        rc = e.code
    return rc, capsys.readouterr().err


def assert_named_error(rc: int, err: str, path, *words: str) -> None:
    """Exit status 2, one ``error: ...`` line naming ``path`` (and ``words``), no traceback."""
    assert rc == 2, err
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and str(path) in lines[0], err
    for w in words:
        assert w in lines[0], err


def amass_npz(path, T: int = 12, **extra):
    """A small SMPL+H AMASS file (the release's keys) with ``extra`` keys."""
    rng = np.random.default_rng(0)
    np.savez(path, poses=np.c_[rng.normal(scale=0.2, size=(T, 66)), np.zeros((T, 90))],
             trans=np.c_[np.zeros((T, 2)), np.full(T, 0.9)], betas=np.zeros(16), mocap_framerate=np.array(60.0),
             **extra)
    return path


def human_npz(path):
    return save_human(simple_motion("stand", fps=30.0, num_frames=10), path)


# ------------------------------------------------------------------------------ pmx.safe_load

def test_the_payload_runs_when_unpickled_plainly(tmp_path):
    marker = tmp_path / "MARKER"
    pickle.loads(pickle.dumps(Exec(marker)))
    assert marker.read_text() == "ran"
    hand = tmp_path / "HAND"
    pickle.loads(global_call("builtins", "exec", f"open({str(hand)!r}, 'w').write('ran')"))
    assert hand.exists()


@pytest.mark.parametrize("module, name", [("builtins", "exec"), ("builtins", "eval"), ("__builtin__", "eval"),
                                          ("builtins", "getattr"), ("builtins", "__import__"), ("os", "system"),
                                          ("posix", "system"), ("subprocess", "Popen"), ("numpy", "load"),
                                          ("numpy", "fromfile"), ("copyreg", "_reconstructor")])
def test_the_unpickler_refuses_every_name_but_the_allowed_ones(tmp_path, marker, module, name):
    """Names, not modules: numpy's ``ndarray`` passes, its ``load`` does not."""
    code = f"open({str(marker)!r}, 'w').write('ran')" if name in ("exec", "eval") else f"touch {marker}"
    path = tmp_path / "crafted.pkl"
    path.write_bytes(global_call(module, name, code))
    with pytest.raises(safe_load.UntrustedFileError) as e:
        safe_load.load_pickle(path)
    assert str(e.value) == (f"{path}: refused to unpickle {module}.{name}: pmx unpickles only NumPy arrays and "
                            "plain containers (docs/untrusted_files.md)")


def test_the_allowed_names_are_numpy_reconstruction_and_plain_containers():
    kinds = {type(v).__name__ for v in safe_load.ALLOWED.values()}
    assert not any(type(v).__name__ == "module" for v in safe_load.ALLOWED.values()), kinds
    callables = {f"{m}.{n}" for (m, n), v in safe_load.ALLOWED.items() if not isinstance(v, type)}
    assert callables == {"numpy.core.multiarray._reconstruct", "numpy._core.multiarray._reconstruct",
                         "numpy.core.multiarray.scalar", "numpy._core.multiarray.scalar",
                         "numpy.core.numeric._frombuffer", "numpy._core.numeric._frombuffer", "_codecs.encode"}
    classes = {v for v in safe_load.ALLOWED.values() if isinstance(v, type)}
    assert classes == {np.ndarray, np.dtype, dict, list, tuple, set, frozenset, bytes, bytearray, complex,
                       collections.OrderedDict}


@pytest.mark.parametrize("protocol", range(0, pickle.HIGHEST_PROTOCOL + 1))
def test_arrays_scalars_and_containers_unpickle_at_every_protocol(protocol):
    obj = {"a": np.arange(6.0).reshape(2, 3).T, "b": np.float32(2.5), "c": [1, (2, b"xy")], "d": {"e": {3, 4}},
           "f": np.zeros(3, dtype=[("x", "<f4"), ("y", "<i8")]), "g": "text", "h": 1 + 2j}
    back = safe_load.unpickle(io.BytesIO(pickle.dumps(obj, protocol=protocol)), "memory")
    assert back.keys() == obj.keys()
    np.testing.assert_array_equal(back["a"], obj["a"])
    assert back["b"] == obj["b"] and back["b"].dtype == np.float32
    assert (back["c"], back["d"], back["g"], back["h"]) == (obj["c"], obj["d"], obj["g"], obj["h"])
    assert back["f"].dtype == obj["f"].dtype


def test_npz_object_arrays_are_refused_and_never_read(tmp_path, marker):
    path = tmp_path / "a.npz"
    np.savez(path, x=np.arange(3), payload=np.array(Exec(marker), dtype=object))
    with pytest.raises(safe_load.UntrustedFileError, match=rf"{path}: array 'payload' is an object array"):
        safe_load.read_npz(path)
    arrays, objects = safe_load.read_npz_without_objects(path)
    assert sorted(arrays) == ["x"] and objects == ["payload"]
    assert safe_load.npz_keys(path) == ["x", "payload"]


@pytest.mark.parametrize("content, what", [
    (b"", "the file is empty"),
    (b"\x00\x00\x00\x20ftypisom" + bytes(200), "the file is another format (it starts with b'\\x00\\x00\\x00 ftyp')"),
    (b"\x93NUMPY" + bytes(100), "the file is a single .npy array")])
def test_a_file_that_is_no_npz_is_named(tmp_path, content, what):
    path = tmp_path / "clip.npz"
    path.write_bytes(content)
    with pytest.raises(safe_load.UntrustedFileError) as e:
        safe_load.read_npz(path)
    assert str(e.value) == f"{path}: not an .npz archive (a zip of .npy arrays): {what}"


def test_a_raw_pickle_named_npz_or_npy_is_refused_unread(tmp_path, marker):
    for name, read in (("raw.npz", safe_load.read_npz), ("raw.npy", safe_load.read_npy),
                       ("raw2.npy", safe_load.read_npy_pickle), ("keys.npz", safe_load.npz_keys)):
        path = tmp_path / name
        path.write_bytes(pickle.dumps(Exec(marker)))
        with pytest.raises(safe_load.UntrustedFileError, match=rf"{path}: not an? \.np[yz].*Python pickle"):
            read(path)


def test_a_truncated_npz_is_named(tmp_path):
    path = tmp_path / "a.npz"
    np.savez_compressed(path, x=np.random.default_rng(0).normal(size=(200, 50)))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(safe_load.UntrustedFileError, match=rf"{path}: not a readable \.npz archive"):
        safe_load.read_npz(path)


def test_npy_object_arrays_refused_and_pickled_dicts_restricted(tmp_path, marker):
    path = tmp_path / "o.npy"
    np.save(path, np.array(Exec(marker), dtype=object), allow_pickle=True)
    with pytest.raises(safe_load.UntrustedFileError, match=rf"{path}: the file is an object array"):
        safe_load.read_npy(path)
    with pytest.raises(safe_load.UntrustedFileError, match=rf"{path}: refused to unpickle builtins\.exec"):
        safe_load.read_npy_pickle(path)
    np.save(path, {"a": np.arange(3.0), "b": [1, 2]}, allow_pickle=True)
    d = safe_load.read_npy_pickle(path).item()
    assert d["b"] == [1, 2] and d["a"].tolist() == [0.0, 1.0, 2.0]
    np.save(path, np.arange(4))
    assert safe_load.read_npy_pickle(path).tolist() == [0, 1, 2, 3]


# ------------------------------------------------------------------------------ the loaders

def test_amass_object_gender_is_not_unpickled_and_asks_for_gender(tmp_path, marker):
    path = amass_npz(tmp_path / "walk_poses.npz", gender=np.array(Exec(marker), dtype=object))
    with pytest.raises(amass.AmassError, match=rf"{path}: 'gender' is stored as an object array .* pass the "
                                               r"subject's gender \(--gender female\|male\|neutral\)"):
        amass.read_amass(path)
    m = load_human(path, gender="female")
    assert m.metadata["gender"] == "female" and m.num_frames == 12
    # the release's object gender (a pickled str): the same, nothing of it read
    amass_npz(path, gender=np.array("male", dtype=object))
    with pytest.raises(amass.AmassError, match="pass the subject's gender"):
        load_human(path)


def test_amass_string_gender_is_read_and_extra_object_keys_ignored_unread(tmp_path, marker):
    for stored in (np.array("female"), np.array(b"female")):
        path = amass_npz(tmp_path / "a.npz", gender=stored, extra=np.array(Exec(marker), dtype=object))
        m = amass.read_amass(path)
        assert m.metadata["gender"] == "female" and m.metadata["object_keys_ignored"] == ["extra"]
        assert amass.read_amass(path, gender="neutral").metadata["gender"] == "neutral"


def test_amass_object_pose_keys_are_an_error(tmp_path, marker):
    path = tmp_path / "a.npz"
    np.savez(path, poses=np.array(Exec(marker), dtype=object), trans=np.zeros((3, 3)), mocap_framerate=60.0)
    with pytest.raises(amass.AmassError, match=rf"{path}: 'poses' is an object array"):
        amass.read_amass(path)


def test_a_raw_pickle_named_npz_reaches_no_loader(tmp_path, marker):
    path = tmp_path / "pred.npz"
    path.write_bytes(pickle.dumps(Exec(marker)))
    with pytest.raises(ValueError, match=rf"{path}: not an \.npz archive .* a Python pickle"):
        load_human(path)


def test_motionpro_smpl_npy_goes_through_the_restricted_unpickler(tmp_path, marker):
    folder, seq = write_small(tmp_path)
    smpl = {k: np.asarray(v) for k, v in seq.smpl.items()}
    np.save(folder / "smpl.npy", dict(smpl, note=Exec(marker)), allow_pickle=True)
    with pytest.raises(ValueError, match=rf"{folder / 'smpl.npy'}: refused to unpickle builtins\.exec"):
        motionpro.read_sequence(folder)
    np.save(folder / "smpl.npy", smpl, allow_pickle=True)   # the release's layout reads
    assert motionpro.read_sequence(folder).smpl["body_pose"].shape == (8, 69)
    np.save(folder / "bbox.npy", np.array(Exec(marker), dtype=object), allow_pickle=True)
    with pytest.raises(ValueError, match=rf"{folder / 'bbox.npy'}: the file is an object array"):
        motionpro.read_sequence(folder)


@pytest.mark.parametrize("module, name", [("builtins", "exec"), ("scipy.sparse", "save_npz"), ("chumpy", "ch")])
def test_smpl_pkl_allows_exact_names_only(tmp_path, marker, module, name):
    path = tmp_path / "SMPL_NEUTRAL.pkl"
    path.write_bytes(b"(dp0\nS'v_template'\np1\n" + global_call(module, name, f"open({str(marker)!r}, 'w')")[:-1]
                     + b"s.")
    with pytest.raises(ValueError, match=rf"{path}: refused to unpickle {module}\.{name}"):
        BodyModel.from_file(path)


def test_policy_bundle_and_portable_state_refuse_object_arrays(tmp_path, marker):
    from pmx.rl import portable
    from pmx.rl.bundle import load_bundle
    (tmp_path / "policy").mkdir()
    (tmp_path / "policy" / "policy.json").write_text('{"num_layers": 1}')
    np.savez(tmp_path / "policy" / "policy.npz", **{"layer0/kernel": np.array(Exec(marker), dtype=object)})
    with pytest.raises(ValueError, match=r"policy\.npz: array 'layer0/kernel' is an object array"):
        load_bundle(tmp_path)
    np.savez(tmp_path / "state.npz", __portable__=np.array(Exec(marker), dtype=object))
    with pytest.raises(portable.PortableError, match=r"state\.npz: not a readable portable .* '__portable__' is an "
                                                     r"object array"):
        portable.load(tmp_path / "state.npz")


def test_motion_npz_object_arrays_are_a_motion_file_error(tmp_path, marker):
    from pmx.motion import MotionFileError, load_motion
    path = tmp_path / "clip.npz"
    np.savez(path, fps=50.0, joint_pos=np.array(Exec(marker), dtype=object))
    with pytest.raises(MotionFileError, match=rf"{path}: array 'joint_pos' is an object array"):
        load_motion(path)


# ------------------------------------------------------------------------------ the commands

def test_data_commands_on_an_amass_file_with_an_object_gender(tmp_path, marker, capsys):
    from pmx.data.__main__ import main
    (tmp_path / "in").mkdir()
    path = amass_npz(tmp_path / "in" / "walk_poses.npz", gender=np.array(Exec(marker), dtype=object))
    for argv in (["info", path], ["convert", path, "--out", tmp_path / "out"],
                 ["synth", "--motion", path, "--out", tmp_path / "synth", "--no-rgb"]):
        assert_named_error(*run_cli(main, argv, capsys), path, "--gender")
    assert not (tmp_path / "out").exists() and not (tmp_path / "synth").exists()
    rc, err = run_cli(main, ["info", path, "--gender", "male", "--json"], capsys)
    assert rc == 0, err
    rc, err = run_cli(main, ["convert", path, "--out", tmp_path / "out", "--gender", "female"], capsys)
    assert rc == 0, err
    assert load_human(tmp_path / "out" / "walk_poses.npz").metadata["gender"] == "female"


def test_retarget_refuses_the_payloads(tmp_path, marker, capsys):
    from pmx.retarget.__main__ import main
    gender = amass_npz(tmp_path / "a.npz", gender=np.array(Exec(marker), dtype=object))
    raw = tmp_path / "raw.npz"
    raw.write_bytes(pickle.dumps(Exec(marker)))
    assert_named_error(*run_cli(main, [gender, "--out", tmp_path / "o.npz"], capsys), gender, "--gender")
    assert_named_error(*run_cli(main, [raw, "--out", tmp_path / "o.npz"], capsys), raw, "Python pickle")
    folder, _ = write_small(tmp_path / "mp")
    np.save(folder / "smpl.npy", {"betas": Exec(marker)}, allow_pickle=True)
    assert_named_error(*run_cli(main, [folder, "--out", tmp_path / "o.npz"], capsys), folder / "smpl.npy",
                       "builtins.exec")
    assert not (tmp_path / "o.npz").exists()


def test_data_info_and_convert_refuse_raw_pickles_and_pickled_sequences(tmp_path, marker, capsys):
    from pmx.data.__main__ import main
    raw = tmp_path / "raw.npz"
    raw.write_bytes(pickle.dumps(Exec(marker)))
    assert_named_error(*run_cli(main, ["info", raw], capsys), raw, "Python pickle")
    assert_named_error(*run_cli(main, ["convert", raw, "--out", tmp_path / "out"], capsys), raw, "Python pickle")
    folder, _ = write_small(tmp_path / "mp")
    np.save(folder / "smpl.npy", {"betas": Exec(marker)}, allow_pickle=True)
    assert_named_error(*run_cli(main, ["info", folder], capsys), folder / "smpl.npy", "builtins.exec")


def test_eval_mocap_refuses_a_raw_pickle_prediction_and_a_crafted_body_model(tmp_path, marker, capsys):
    from pmx.eval.__main__ import main
    gt = human_npz(tmp_path / "gt.npz")
    raw = tmp_path / "pred.npz"
    raw.write_bytes(pickle.dumps(Exec(marker)))
    assert_named_error(*run_cli(main, ["mocap", "--pred", raw, "--gt", gt], capsys), raw, "Python pickle")
    pkl = tmp_path / "SMPL_NEUTRAL.pkl"
    pkl.write_bytes(pickle.dumps({"v_template": Exec(marker)}, protocol=2))
    assert_named_error(*run_cli(main, ["mocap", "--pred", gt, "--gt", gt, "--body-model", pkl], capsys), pkl,
                       "--body-model", "refused to unpickle __builtin__.exec")


def test_estimator_train_refuses_a_crafted_smpl_file(tmp_path, marker, capsys):
    from pmx.estimator.__main__ import main
    pkl = tmp_path / "SMPL_NEUTRAL.pkl"
    pkl.write_bytes(pickle.dumps({"v_template": Exec(marker)}, protocol=2))
    argv = ["train", "--data", tmp_path / "none", "--out", tmp_path / "run", "--config", "tiny", "--smpl", pkl]
    assert_named_error(*run_cli(main, argv, capsys), pkl, "--smpl", "refused to unpickle __builtin__.exec")
    assert not (tmp_path / "run").exists()
