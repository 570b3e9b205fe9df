"""The motion a bundle was trained on (``pmx.eval.trained_motion``): the content hash it is known by,
``pmx.eval policy`` / ``onnx`` defaulting ``--motion`` to it, and the check that an evaluation's clips
are the run's (``--allow-other-motion``). Plain CPU MuJoCo with the hand-built reference-following
bundle (``pmx.eval.reference_bundle``), whose ``policy.json`` is given the motion record a trained
run writes (``pmx.train_policy.bundle_metadata``: ``motion``, ``library``, ``input_fps``)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from pmx.control_rate import CONTROL_FPS
from pmx.eval.__main__ import main
from pmx.eval.reference_bundle import reference_following_bundle
from pmx.g1 import constants as g1
from pmx.motion import default_motion, load_motion
from pmx.motion.library import (DEFAULT_MOTION_SOURCE, MotionLibrary, clip_hashes, clip_sha256,
                                float32_clip_sha256, load_library)

REPO = Path(__file__).resolve().parents[1]
LIBRARY_RUN = REPO / "experiments" / "results" / "library_g1_moves_gpu" / "psp"


def _run(tmp_path: Path, name: str, library: MotionLibrary | None, motion_src, input_fps=None) -> Path:
    """A run folder whose bundle records ``motion_src`` and, unless ``library`` is None (a bundle
    written before bundles recorded their library), the library record with its content hashes."""
    run = tmp_path / name
    reference_following_bundle(run / "policy", motion=default_motion(duration=1.0))
    meta_file = run / "policy" / "policy.json"
    meta = json.loads(meta_file.read_text())
    meta.update(motion=motion_src, kp=[g1.kp(j) for j in g1.JOINT_NAMES], kd=[g1.kd(j) for j in g1.JOINT_NAMES])
    if library is not None:
        meta.update(library=library.record(), input_fps=input_fps)
    meta_file.write_text(json.dumps(meta))
    return run


def _policy(run, *args):
    return main(["policy", "--run", str(run), "--trials", "1", "--quiet", "--json", str(Path(run) / "r.json"), *args])


def _result(run) -> dict:
    return json.loads((Path(run) / "r.json").read_text())


def test_the_content_hash_is_of_the_clip_not_its_file(tmp_path, real_data):
    """One clip saved under two names with other metadata (different npz bytes) hashes the same;
    a one-frame change does not; a 60-fps CSV loaded at 60 fps hashes as the GPU machine hashed it
    when it trained the committed library bundle (recorded in its policy.json); at 30 fps it does not."""
    m = default_motion(duration=1.0)
    a, b = m.save(tmp_path / "a.npz"), m.replace(metadata={"note": "other"}).save(tmp_path / "sub" / "b.npz")
    assert a.read_bytes() != b.read_bytes()
    assert clip_sha256(load_motion(a)) == clip_sha256(load_motion(b)) == clip_sha256(m)
    jp = m.joint_pos.copy()
    jp[3, 0] += 1e-3
    assert clip_sha256(m.replace(joint_pos=jp)) != clip_sha256(m)
    # the committed library bundle's grid hash of B_HandsUp (from the GPU machine's training; re-recorded
    # under the grid hash, experiments/results/library_g1_moves_gpu/README.md) is this machine's at 60 fps;
    # not at 30. A record of before the grid hash (its float32 hash, made here in this process) matches too
    recorded = {c["name"]: c["sha256"] for c in json.loads((LIBRARY_RUN / "policy" / "policy.json").read_text())
                ["library"]["clips"]}
    csv = real_data("B_HandsUp.csv")
    at60 = load_library([csv], input_fps=60.0, progress=False).motions[0]
    assert clip_sha256(at60) == recorded["B_HandsUp"]
    import types
    from pmx.eval.trained_motion import TrainedMotionError, check_clips
    lib = MotionLibrary.single(at60, "B_HandsUp", str(csv))
    old = types.SimpleNamespace(meta={"library": {"clips": [{"name": "B_HandsUp", "frames": at60.num_frames,
                                                            "sha256": float32_clip_sha256(at60)}]}})
    assert "1 of 1 clip(s) matched to the run's by content hash" in check_clips(old, lib)[0]
    old.meta["library"]["clips"][0]["sha256"] = float32_clip_sha256(m)   # another clip's older hash
    with pytest.raises(TrainedMotionError, match="not the motion"):
        check_clips(old, lib)
    assert recorded["B_HandsUp"] not in clip_hashes(load_library([csv], input_fps=30.0, progress=False).motions[0])


def test_the_content_hash_is_of_values_on_its_grid(real_data):
    """clip_sha256 is the SHA-256 of the clip's arrays rounded to HASH_GRID (a hand computation); a
    last-bit change of every value that is not within that change of a rounding boundary (what another
    processor's trigonometry gives) leaves it, a change by one grid step of one value does not; the
    older float32 hash changes with any bit."""
    import hashlib
    from pmx.motion.library import HASH_ARRAYS, HASH_GRID
    m = load_library([real_data("B_HandsUp.csv")], input_fps=60.0, progress=False).motions[0]
    h = hashlib.sha256(f"pmx-clip-v2 fps={float(m.fps)!r} grid={HASH_GRID!r}".encode())
    for k in HASH_ARRAYS:
        h.update(np.round(np.asarray(getattr(m, k), np.float64) / HASH_GRID).astype(np.int64).tobytes())
    assert clip_sha256(m) == h.hexdigest()
    moved = {}
    for k in HASH_ARRAYS:
        x = np.asarray(getattr(m, k))
        up = np.nextafter(x, np.inf)
        # the values whose one-ulp step crosses no rounding boundary of the grid (nearly all of them)
        safe = np.rint(np.asarray(x, np.float64) / HASH_GRID) == np.rint(np.asarray(up, np.float64) / HASH_GRID)
        assert safe.mean() > 0.99
        moved[k] = np.where(safe, up, x).astype(x.dtype)
    nudged = m.replace(**moved)
    assert not np.array_equal(nudged.joint_pos, m.joint_pos)
    assert clip_sha256(nudged) == clip_sha256(m) and float32_clip_sha256(nudged) != float32_clip_sha256(m)
    jp = m.joint_pos.copy()
    jp[5, 3] += HASH_GRID
    assert clip_sha256(m.replace(joint_pos=jp)) != clip_sha256(m)


def test_without_motion_a_default_run_is_evaluated_on_the_bundled_default(tmp_path, capsys):
    """A run of ``make train-policy`` (no --motion) records the bundled default; the evaluation
    regenerates it, checks its hash and says so; the result holds that clip."""
    run = _run(tmp_path, "default", MotionLibrary.default(), DEFAULT_MOTION_SOURCE)
    assert _policy(run) == 0
    out = capsys.readouterr().out
    assert f"motion: the run's own motion, default_motion ({DEFAULT_MOTION_SOURCE}, content sha256 " in out
    assert "its content hash as recorded" in out
    res = _result(run)
    assert res["library"] == MotionLibrary.default().record() and res["settings"]["motion"] == []
    assert res["motion_taken"].startswith("the run's own motion")


def test_without_motion_the_recorded_file_is_taken_only_while_it_is_the_same(tmp_path, capsys):
    """The recorded file is taken while its content hash is the recorded one (a CSV at the bundle's
    input_fps); changed or gone, the command fails with one line naming the file and the flag."""
    csv = shutil.copy(REPO / "tests" / "data" / "B_HandsUp.csv", tmp_path / "handsup.csv")
    lib = load_library([csv], input_fps=60.0, progress=False)
    run = _run(tmp_path, "csv", lib, str(csv), input_fps=60.0)
    assert _policy(run) == 0
    assert f"motion: the run's own motion, handsup ({csv}, content sha256 {lib.hashes[0][:12]}" in capsys.readouterr().out
    assert _result(run)["library"]["clips"][0]["sha256"] == lib.hashes[0]

    lines = Path(csv).read_text().splitlines()
    Path(csv).write_text("\n".join(lines[:-10]) + "\n")          # the clip shortened: another content
    assert _policy(run) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith(f"error: {csv}: not the clip 'handsup' the run was trained on")
    assert "pass --motion FILE" in err

    Path(csv).unlink()
    assert _policy(run) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"error: {csv}: the run's motion (recorded in {run / 'policy' / 'policy.json'}) is not here: "
                   f"pass --motion FILE (the same clip)")


def test_another_motion_is_an_error_naming_both_unless_allowed(tmp_path, capsys):
    """Evaluating a run on a clip it did not train on fails naming the clip and the run's motion, and
    passes with --allow-other-motion (the note names both); the run's own clip under another file
    name and format is matched by its content."""
    own = default_motion(duration=1.0)
    own_file = own.save(tmp_path / "own.npz")
    lib = load_library([own_file], progress=False)
    run = _run(tmp_path, "run", lib, str(own_file))
    other = default_motion(duration=1.5).save(tmp_path / "other.npz")
    assert _policy(run, "--motion", str(other)) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert f"other ({other}, content sha256 " in err and f"own ({own_file}, content sha256 " in err
    assert err.endswith("pass --allow-other-motion to evaluate it on another motion")
    assert _policy(run, "--motion", str(other), "--allow-other-motion") == 0
    out = capsys.readouterr().out
    assert "note: other (" in out and "(--allow-other-motion)" in out
    renamed = own.replace(metadata={"copied": True}).save(tmp_path / "elsewhere" / "renamed.npz")
    assert _policy(run, "--motion", str(renamed)) == 0
    assert "note: 1 of 1 clip(s) matched to the run's by content hash" in capsys.readouterr().out


def test_an_older_bundle_without_hashes_is_matched_by_file_name(tmp_path, capsys):
    """A bundle written before bundles recorded their library (the committed H200 bundles): a clip
    of the recorded file's name is taken, with a note; another name is an error unless allowed; the
    default is the recorded file as it stands."""
    own = default_motion(duration=1.0).save(tmp_path / "clip.npz")
    run = _run(tmp_path, "old", None, str(tmp_path / "gone" / "clip.npz"))
    assert _policy(run, "--motion", str(own)) == 0
    assert "note: clips matched to the run's by file name" in capsys.readouterr().out
    assert _policy(run, "--motion", str(default_motion(duration=1.0).save(tmp_path / "other_name.npz"))) == 2
    assert "other_name (" in capsys.readouterr().err
    assert _policy(run) == 2
    assert f"{tmp_path / 'gone' / 'clip.npz'}: the run's motion" in capsys.readouterr().err
    (tmp_path / "gone").mkdir()
    shutil.copy(own, tmp_path / "gone" / "clip.npz")
    assert _policy(run) == 0
    assert "by its recorded path only: the bundle records no content hash" in capsys.readouterr().out


def test_a_bundle_that_records_no_motion_needs_one(tmp_path, capsys):
    run = tmp_path / "bare"
    reference_following_bundle(run / "policy")
    assert _policy(run) == 2
    assert capsys.readouterr().err.strip() == (f"error: {run / 'policy' / 'policy.json'}: the bundle records no "
                                               f"motion it was trained on: pass --motion FILE")
    assert _policy(run, "--motion", str(default_motion(duration=1.0).save(tmp_path / "m.npz"))) == 0
    assert "records no motion it was trained on: the clips are not checked" in capsys.readouterr().out


def test_pbhc_one_hot_finds_its_clip_by_content_hash():
    """A library PBHC policy's clip one-hot: the clip of the motion's content hash, whatever its file
    is called; by name only where no hash matches; neither is an error naming the clips."""
    from pmx.eval.rollout import bundle_clip
    a, b = default_motion(duration=1.0), default_motion(duration=1.5)
    clips = [{"name": "walk", "sha256": clip_sha256(a)}, {"name": "run", "sha256": clip_sha256(b)}]
    renamed = b.replace(metadata={"source": "/x/walk.npz"})     # named like clip 0, the content of clip 1
    assert bundle_clip(clips, renamed, None, "w") == 1
    assert bundle_clip(clips, renamed, (clip_sha256(b), "walk"), "w") == 1
    assert bundle_clip(clips, renamed, ("0" * 64, "walk"), "w") == 0
    with pytest.raises(ValueError, match="none of its clips by content hash or name \\(walk, run\\)"):
        bundle_clip(clips, default_motion(duration=2.0), None, "w")


def test_onnx_defaults_to_the_run_s_clip_and_falls_back_to_its_own(tmp_path, capsys):
    """``pmx.eval onnx`` without --motion takes the exported clip from the bundle beside the file
    (its recorded file, hash checked); with that file gone, the clip the file carries, saying why."""
    pytest.importorskip("onnxruntime")
    from pmx.rl.onnx_export import export_onnx
    own = default_motion(duration=1.0).save(tmp_path / "own.npz")
    run = _run(tmp_path, "run", load_library([own], progress=False), str(own))
    onnx = export_onnx(run, fmt="beyondmimic")
    assert onnx.parent == run / "policy"
    args = ["onnx", "--onnx", str(onnx), "--trials", "1", "--quiet"]
    assert main(args) == 0
    assert f"motion: the run's own motion, own ({own}, content sha256 " in capsys.readouterr().out
    Path(own).unlink()
    assert main(args) == 0
    out = capsys.readouterr().out
    assert f"motion: the file's own reference ({own}: the run's motion (recorded in " in out


def test_the_committed_library_policy_tracks_handsup_found_by_content(tmp_path, capsys, real_data):
    """The committed 48-clip library bundle, trained on a GPU machine from /tmp copies of the G1 Moves
    CSVs, on tests/data's copy of one of them: matched by content hash (the bundle's input_fps
    applies to the .csv), and it completes the clip."""
    assert main(["policy", "--run", str(LIBRARY_RUN), "--motion", str(real_data("B_HandsUp.csv")), "--trials", "1",
                 "--quiet", "--json", str(tmp_path / "r.json")]) == 0
    out = capsys.readouterr().out
    assert ".csv read at 60 fps, the bundle's input_fps" in out
    assert "note: 1 of 1 clip(s) matched to the run's by content hash" in out
    res = _result(tmp_path)
    assert res["aggregate"]["summary"]["SR"] == 1.0
    assert np.isclose(next(iter(res["motions"].values()))["fps"], CONTROL_FPS)


def test_a_finished_run_prints_commands_that_evaluate_it(tmp_path, capsys, monkeypatch):
    """The trainer's last lines (``pmx.train_policy.next_steps``) list the run folder and give the two
    next commands; run as printed (from the folder they were printed in), the first evaluates the
    run on its own motion with no --motion."""
    import shlex

    from pmx.train_policy import next_steps
    monkeypatch.chdir(tmp_path)
    run = _run(tmp_path, "runs/default_psp", MotionLibrary.default(), DEFAULT_MOTION_SOURCE).relative_to(tmp_path)
    lines = next_steps(run)
    assert lines[0] == f"[pmx] made {run}: policy/ (policy/: policy.json, policy.npz)"
    evaluate, video = (shlex.split(x) for x in lines[2:])
    assert evaluate[1:4] == ["-m", "pmx.eval", "policy"] and "--motion" not in evaluate
    assert video[-2:] == ["--video", str(run / "trial0.mp4")]
    assert main(evaluate[3:] + ["--quiet", "--json", "r.json"]) == 0
    assert "motion: the run's own motion, default_motion" in capsys.readouterr().out
