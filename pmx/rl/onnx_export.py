"""``python -m pmx.rl.onnx_export RUN_DIR [--format pmx|beyondmimic|holosoma] [--out FILE] [--joint-order NAMES]``:
the policy bundle as an ONNX model for deployment.

``--format pmx`` (default, ``RUN/policy/policy.onnx``): ``obs`` (batch, obs_dim) float32 (the raw
policy observation, laid out as ``policy.json``'s ``observation_layout``) -> ``actions`` (batch, 29):
observation normalisation (``(obs - obs_mean) / obs_std``), the ELU MLP, the Gaussian mean. Joint
targets are ``default_joint_pos + action_scale * actions``. Metadata, comma-separated:
``joint_names``, ``default_joint_pos``, ``action_scale``, ``joint_stiffness`` (Kp), ``joint_damping``
(Kd), ``effort_limit``, ``observation_names`` (the pieces of ``obs`` in order),
``observation_layout`` (``name:start:stop`` each), ``observation_size``; for PBHC's actor
``observation_history`` (frames per ``history/<term>`` block, newest first); and ``ctrl_dt``,
``policy``, ``motion``, ``pmx_bundle_version`` and the run's environment settings ``pmx_env_config``
(``pmx.rl.onnx_metadata``).

``--format beyondmimic`` (``RUN/policy/policy_beyondmimic.onnx``): the file BeyondMimic's
``whole_body_tracking`` exporter (and mjlab's tracking exporter) writes, which
``motion_tracking_controller`` runs on the robot without a motion file:

* inputs ``obs`` [1, D] float (BeyondMimic's observation layout, see ``docs/observation.md``) and
  ``time_step`` [1, 1] float, cast to an integer index and clamped to at most T-1 (no lower clamp);
* outputs, in this order: ``actions`` [1, 29]; the reference at ``time_step`` of the run's clip, baked
  in as constant tables: ``joint_pos``, ``joint_vel`` [1, 29], ``body_pos_w`` [1, 14, 3],
  ``body_quat_w`` [1, 14, 4] (w x y z), ``body_lin_vel_w``, ``body_ang_vel_w`` [1, 14, 3] of the
  tracked bodies (``body_names``), in the clip's world frame;
* metadata, in BeyondMimic's order and format (lists comma-joined, numbers with 3 decimals):
  ``run_path``, ``joint_names``, ``joint_stiffness``, ``joint_damping``, ``default_joint_pos``,
  ``command_names``, ``observation_names``, ``observation_history_lengths``, ``action_scale``,
  ``anchor_body_name``, ``body_names``; then pmx's own keys (``pmx_*``, see ``PMX_METADATA_KEYS``), and
  ``pmx_env_config``, the run's environment settings (``pmx.rl.onnx_metadata``; a bundle written
  before bundles recorded them has none, and ``pmx.eval onnx`` then asks for them).

The one layout difference between pmx's observation and BeyondMimic's, the order of the six numbers
of ``motion_anchor_ori_b``, is undone inside the graph (a Gather on ``obs``), so the controller feeds
BeyondMimic's layout; what the graph cannot absorb is written to ``pmx_observation_notes``.
``--joint-order NAMES`` writes the joints in another order (BeyondMimic's Isaac Lab policies use
another order than MuJoCo's); the same Gather and the last layer's columns absorb it.

``--format holosoma`` (``RUN/policy/policy_holosoma.onnx``): the same graph for holosoma-inference's
robot-side client (``WholeBodyTrackingPolicy``, ``docs/deployment.md``): ``obs`` in its term order
(sorted by its names; only a policy trained without state estimation, whose terms it can build, is
exported), the output ``ref_quat_xyzw`` added, every metadata value JSON, with the pinned G1 URDF's
text (``robot_urdf``) and the gains as ``kp`` / ``kd`` (``HOLOSOMA_METADATA_KEYS``).

The clip comes from the bundle: bundles written by ``pmx.train_policy`` record it (``policy.npz``'s
``reference/*``, see ``pmx.rl.bundle``). Older bundles need ``--motion FILE`` (``--input-fps`` for a
.csv), which is checked against the bundle's ``motion_sha256`` when present and against its frame count.
Built with the ``onnx`` package from numpy arrays; checked with ``onnx.checker``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import json
import sys
from pathlib import Path
from typing import Annotated, Literal, get_args

import numpy as np
import tyro

from pmx import rotations as R
from pmx.control_rate import CONTROL_FPS
from pmx.flag_types import OptionalPositiveFloat
from pmx.g1 import constants as g1
from pmx.g1 import description as g1_assets
from pmx.motion import MotionFileError, load_motion
from pmx.motion.library import clip_hashes
from pmx.rl.bundle import PolicyBundle, file_sha256, load_bundle, tracked_reference
from pmx.rl.onnx_metadata import BEYONDMIMIC_TERM_NAMES, env_config_entry
from pmx.sim import observations

Format = Literal["pmx", "beyondmimic", "holosoma"]   # pmx's obs -> actions, motion_tracking_controller's, holosoma's
FORMATS = get_args(Format)
FILE_NAMES = {"pmx": "policy.onnx", "beyondmimic": "policy_beyondmimic.onnx", "holosoma": "policy_holosoma.onnx"}
OPSET = 17
BEYONDMIMIC_OPSET = 11          # what BeyondMimic's exporter writes; every node used here exists in it
BEYONDMIMIC_IR_VERSION = 7      # readable by every onnxruntime since 1.6
BEYONDMIMIC_INPUTS = ("obs", "time_step")
BEYONDMIMIC_OUTPUTS = ("actions", "joint_pos", "joint_vel", "body_pos_w", "body_quat_w", "body_lin_vel_w",
                       "body_ang_vel_w")
BEYONDMIMIC_METADATA_KEYS = ("run_path", "joint_names", "joint_stiffness", "joint_damping", "default_joint_pos",
                             "command_names", "observation_names", "observation_history_lengths", "action_scale",
                             "anchor_body_name", "body_names")
PMX_METADATA_KEYS = ("pmx_format", "pmx_policy", "pmx_motion", "pmx_motion_sha256", "pmx_num_frames", "pmx_fps",
                     "pmx_ctrl_dt", "pmx_observation_notes", "pmx_bundle_version")
# holosoma-inference 0.1.3's whole-body-tracking client (policies/wbt.py, WholeBodyTrackingPolicy): the
# outputs it runs by name, the metadata it reads (every value json.loads-ed; robot_urdf for Pinocchio
# kinematics of the anchor; kp / kd, action_scale), and its names of the policy terms it builds
# (get_current_obs_buffer_dict; concatenated sorted by name). It builds no anchor position and no base
# linear velocity: a policy for it is trained without state estimation.
HOLOSOMA_OUTPUTS = ("actions", "joint_pos", "joint_vel", "ref_quat_xyzw")
HOLOSOMA_METADATA_KEYS = ("robot_urdf", "kp", "kd", "action_scale", "joint_names", "default_joint_pos",
                          "observation_names", "anchor_body_name", "body_names", "run_path")
HOLOSOMA_TERM_NAMES = {"command": "motion_command", "motion_anchor_ori_b": "motion_ref_ori_b",
                       "base_ang_vel": "base_ang_vel", "joint_pos_rel": "dof_pos", "joint_vel_rel": "dof_vel",
                       "actions": "actions"}

OBSERVATION_NOTES = (
    "observation = BeyondMimic's policy observation (names, order, frames, no history, no clipping); "
    "motion_anchor_ori_b in BeyondMimic's order [r00,r01,r10,r11,r20,r21] (the graph reorders it for the "
    "network); joints in joint_names order (by default MuJoCo's, the Unitree SDK order): map by name; "
    "joint_pos is relative to default_joint_pos, joint_vel absolute; actions = the previous actions output; "
    "base_lin_vel / base_ang_vel in the pelvis frame (trained on the pelvis IMU site imu_in_pelvis, "
    "0.096 m from the pelvis origin: feed the pelvis IMU velocity or the estimator's pelvis velocity); "
    "joint targets = default_joint_pos + action_scale * actions with Kp = joint_stiffness, Kd = joint_damping; "
    f"{CONTROL_FPS:g} Hz; time_step counts control steps from the clip's first frame; align the clip to the robot by the "
    "anchor's position and yaw at the start (as motion_tracking_controller does)")
HOLOSOMA_NOTES = (
    "observation = holosoma-inference's WholeBodyTrackingPolicy actor_obs: the terms of observation_names, "
    "sorted by name, one step each; motion_ref_ori_b = the rotation from the robot's torso_link (Pinocchio "
    "kinematics of robot_urdf) to the reference's, yaw offsets at the start removed, as [r00,r01,r10,r11,r20,r21]; "
    "joints in joint_names order (the G1 SDK's, holosoma's g1-29dof dof_names); dof_pos relative to "
    "default_joint_pos (holosoma's g1-29dof default_dof_angles); base_ang_vel the pelvis IMU gyro; actions = the "
    "previous actions output (0 at the start); joint targets = default_joint_pos + action_scale * actions with "
    f"kp, kd; {CONTROL_FPS:g} Hz; time_step counts control steps from the clip's first frame; ref_quat_xyzw = the "
    "reference torso_link orientation (x y z w) at time_step. holosoma feeds the reference of the previous run "
    "(frame k-1 at step k): its effect is measured in docs/deployment.md")


# ----------------------------------------------------------------------------------- metadata
def _text(value) -> str:
    return f"{value:.9g}" if isinstance(value, float) else str(value)


def _csv(values) -> str:
    return ",".join(_text(v) for v in values)


def beyondmimic_value(value) -> str:
    """A metadata value as BeyondMimic's exporter writes it: a list is comma-joined with numbers
    (int or float) at 3 decimals and anything else as ``str``; a scalar is ``str(value)``."""
    if isinstance(value, (list, tuple)):
        return ",".join(f"{x:.3f}" if isinstance(x, (int, float)) and not isinstance(x, bool) else str(x)
                        for x in value)
    return str(value)


def metadata(bundle: PolicyBundle) -> dict[str, str]:
    """The pmx-format file's metadata. ``observation_names`` names the pieces of ``obs`` in their
    order and ``observation_layout`` their spans (``name:start:stop``, comma-joined), from the
    bundle's ``observation_layout``: for BeyondMimic's observation the terms; for PBHC's actor the
    current frame's terms, the ``history/<term>`` blocks (``observation_history`` frames each,
    newest first) and the phase, 470 numbers (``observation_size``)."""
    m = bundle.meta
    layout = m.get("observation_layout") or []
    names = [n for n, _, _ in layout] or list(m["observation_terms"])
    out = {"joint_names": _csv(m["joint_names"]), "default_joint_pos": _csv(m["default_joint_pos"]),
           "action_scale": _csv(m["action_scale"]), "joint_stiffness": _csv(m["kp"]),
           "joint_damping": _csv(m["kd"]), "observation_names": _csv(names),
           "ctrl_dt": f"{m['ctrl_dt']:.9g}", "policy": str(m.get("policy", "")),
           "motion": str(m.get("motion", "")), "pmx_bundle_version": str(m.get("bundle_version", ""))}
    if layout:
        out["observation_layout"] = _csv(f"{n}:{a}:{b}" for n, a, b in layout)
        out["observation_size"] = str(int(layout[-1][2]))
    if m.get("observation_history"):
        out["observation_history"] = str(int(m["observation_history"]))
        out["observation_history_order"] = "newest first"
    if "effort_limit" in m:
        out["effort_limit"] = _csv(m["effort_limit"])
    out.update(env_config_entry(m.get("env_config")))
    return out


def beyondmimic_observation_names(pmx_terms) -> list[str]:
    return [BEYONDMIMIC_TERM_NAMES.get(t, t) for t in pmx_terms]


def beyondmimic_metadata(bundle: PolicyBundle, run_path: str, num_frames: int, motion: str,
                         motion_sha256: str, joint_order=None) -> dict[str, str]:
    """The metadata_props of the BeyondMimic-layout file, BeyondMimic's keys first, in its order;
    the per-joint lists in ``joint_order`` (default: the bundle's joint order)."""
    m = bundle.meta
    terms = list(m["observation_terms"])
    perm = joint_permutation(m["joint_names"], joint_order)
    per_joint = lambda key: [float(m[key][j]) for j in perm]  # noqa: E731
    values = {
        "run_path": run_path,
        "joint_names": [m["joint_names"][j] for j in perm],
        "joint_stiffness": per_joint("kp"),
        "joint_damping": per_joint("kd"),
        "default_joint_pos": per_joint("default_joint_pos"),
        "command_names": ["motion"],
        "observation_names": beyondmimic_observation_names(terms),
        "observation_history_lengths": [1] * len(terms),   # no history: BeyondMimic writes 1 per term
        "action_scale": per_joint("action_scale"),
        "anchor_body_name": g1.ANCHOR_BODY,
        "body_names": list(g1.TRACKED_BODIES),
    }
    out = {k: beyondmimic_value(values[k]) for k in BEYONDMIMIC_METADATA_KEYS}
    out.update({k: _text(v) for k, v in pmx_keys(bundle, "beyondmimic", num_frames, motion, motion_sha256,
                                                   OBSERVATION_NOTES).items()})
    out.update(env_config_entry(m.get("env_config")))
    return out


def pmx_keys(bundle: PolicyBundle, fmt: str, num_frames: int, motion: str, motion_sha256: str,
             notes: str) -> dict:
    """pmx's own keys of a deployment file (``PMX_METADATA_KEYS``), as values (each layout encodes them)."""
    m = bundle.meta
    return {"pmx_format": fmt, "pmx_policy": str(m.get("policy", "")), "pmx_motion": motion,
            "pmx_motion_sha256": motion_sha256, "pmx_num_frames": int(num_frames),
            "pmx_fps": 1.0 / float(m["ctrl_dt"]), "pmx_ctrl_dt": float(m["ctrl_dt"]),
            "pmx_observation_notes": notes, "pmx_bundle_version": str(m.get("bundle_version", ""))}


def holosoma_term_order(pmx_terms) -> list[str]:
    """The policy terms in the order holosoma-inference's ``WholeBodyTrackingPolicy`` concatenates
    them (its names sorted, ``HOLOSOMA_TERM_NAMES``). A term it does not build is an error naming it."""
    missing = [t for t in pmx_terms if t not in HOLOSOMA_TERM_NAMES]
    if missing:
        raise ValueError(
            f"holosoma-inference's WholeBodyTrackingPolicy cannot supply the policy's observation terms "
            f"{', '.join(missing)} (it builds only {', '.join(sorted(HOLOSOMA_TERM_NAMES.values()))}): a policy "
            f"for it is trained with `python -m pmx.train_policy --no-state-estimation`")
    return sorted(pmx_terms, key=HOLOSOMA_TERM_NAMES.__getitem__)


def holosoma_metadata(bundle: PolicyBundle, run_path: str, num_frames: int, motion: str,
                      motion_sha256: str) -> dict[str, str]:
    """The metadata_props of the holosoma-layout file, every value JSON (``HOLOSOMA_METADATA_KEYS``,
    then pmx's keys and the URDF's provenance)."""
    m = bundle.meta
    urdf = g1_assets.upstream_urdf().read_text()
    values = {
        "robot_urdf": urdf,
        "kp": [float(x) for x in m["kp"]],
        "kd": [float(x) for x in m["kd"]],
        "action_scale": [float(x) for x in m["action_scale"]],
        "joint_names": list(m["joint_names"]),
        "default_joint_pos": [float(x) for x in m["default_joint_pos"]],
        "observation_names": [HOLOSOMA_TERM_NAMES[t] for t in holosoma_term_order(m["observation_terms"])],
        "anchor_body_name": g1.ANCHOR_BODY,
        "body_names": list(g1.TRACKED_BODIES),
        "run_path": run_path,
        **pmx_keys(bundle, "holosoma", num_frames, motion, motion_sha256, HOLOSOMA_NOTES),
        "pmx_robot_urdf": f"{g1_assets.PACKAGE}=={g1_assets.VERSION}:{g1_assets.SUBDIR}{g1_assets.URDF_NAME}",
        "pmx_robot_urdf_sha256": hashlib.sha256(urdf.encode()).hexdigest(),
        **env_config_entry(m.get("env_config")),   # its JSON text, itself JSON-encoded below as holosoma reads
    }
    return {k: json.dumps(v) for k, v in values.items()}


# ------------------------------------------------------------------------------ observation layout
def sixd_permutation() -> np.ndarray:
    """``perm`` with ``pmx_6d[k] == beyondmimic_6d[perm[k]]``: pmx's ``R.mat_to_6d`` stacks the first
    two columns of the rotation matrix ([r00,r10,r20,r01,r11,r21]); BeyondMimic flattens the (3, 2)
    block row by row ([r00,r01,r10,r11,r20,r21]). Derived from both definitions on a generic matrix."""
    m = np.arange(9, dtype=np.float64).reshape(3, 3) + 1.0
    pmx = np.asarray(R.mat_to_6d(m))
    bm = m[:, :2].reshape(-1)
    perm = np.array([int(np.flatnonzero(bm == v)[0]) for v in pmx])
    assert sorted(perm.tolist()) == list(range(6))
    return perm


def joint_permutation(bundle_joints, joint_order=None) -> np.ndarray:
    """``perm`` with ``joint_order[i] == bundle_joints[perm[i]]``: where each joint of the file's order
    sits in the bundle's. ``joint_order`` must name each of the bundle's joints once (None: the
    bundle's own order)."""
    bundle_joints = list(bundle_joints)
    if joint_order is None:
        return np.arange(len(bundle_joints))
    order = list(joint_order)
    unknown = [n for n in order if n not in bundle_joints]
    missing = [n for n in bundle_joints if n not in order]
    if unknown or missing or len(order) != len(bundle_joints):
        raise ValueError(f"joint order must name each of the bundle's {len(bundle_joints)} joints once: unknown "
                         f"{unknown}, missing {missing}, {len(order)} names given")
    return np.array([bundle_joints.index(n) for n in order])


# the policy terms whose entries are one per joint (the command: positions, then velocities)
_PER_JOINT_TERMS = {"command": 2, "joint_pos_rel": 1, "joint_vel_rel": 1, "actions": 1}


def beyondmimic_to_pmx_index(pmx_terms, joint_perm=None, file_terms=None) -> np.ndarray:
    """Index vector ``idx`` with ``obs_pmx = obs_beyondmimic[idx]`` for the policy terms ``pmx_terms``:
    the six numbers of ``motion_anchor_ori_b`` reordered and, with ``joint_perm``
    (``joint_permutation``: the file's joint ``i`` is the bundle's ``joint_perm[i]``), every per-joint
    entry taken from where the file's joint order puts it. ``file_terms``: the order of the terms in
    the file's ``obs`` (the same terms; default pmx's, which is BeyondMimic's), e.g. holosoma's
    (``holosoma_term_order``)."""
    layout = observations.layout(pmx_terms)
    order = list(pmx_terms) if file_terms is None else list(file_terms)
    if sorted(order) != sorted(pmx_terms):
        raise ValueError(f"file term order {order} is not an order of the policy terms {list(pmx_terms)}")
    size = {name: stop - start for name, start, stop in layout}
    file_start = dict(zip(order, np.cumsum([0] + [size[n] for n in order[:-1]]).tolist()))
    idx = np.empty(layout[-1][2], np.int64)
    for name, start, stop in layout:
        local = np.arange(stop - start)
        if name == "motion_anchor_ori_b":
            local = sixd_permutation()
        elif joint_perm is not None and name in _PER_JOINT_TERMS:
            n = len(joint_perm)
            file_pos = np.argsort(joint_perm)   # bundle joint j sits at file position file_pos[j]
            local = np.concatenate([block * n + file_pos for block in range(_PER_JOINT_TERMS[name])])
        idx[start:stop] = file_start[name] + local
    return idx


# --------------------------------------------------------------------------------------- graphs
def _mlp_nodes(bundle: PolicyBundle, x: str, helper, numpy_helper, out_perm=None):
    """The MLP's nodes; ``out_perm`` reorders the outputs (``actions[i] = mean[out_perm[i]]``) by
    permuting the last layer's columns."""
    nodes, inits = [], []
    for i, (k, b) in enumerate(bundle.layers):
        last = i == len(bundle.layers) - 1
        k, b = np.asarray(k, np.float32), np.asarray(b, np.float32)
        if last and out_perm is not None:
            k, b = k[:, out_perm], b[out_perm]
        inits += [numpy_helper.from_array(np.ascontiguousarray(k), f"layer{i}/kernel"),
                  numpy_helper.from_array(np.ascontiguousarray(b), f"layer{i}/bias")]
        lin = "actions" if last else f"layer{i}/linear"
        nodes.append(helper.make_node("Gemm", [x, f"layer{i}/kernel", f"layer{i}/bias"], [lin], name=f"layer{i}"))
        if not last:
            nodes.append(helper.make_node("Elu", [lin], [f"layer{i}/elu"], alpha=1.0))
            x = f"layer{i}/elu"
    return nodes, inits


def build_model(bundle: PolicyBundle):
    """The ONNX ModelProto of a bundle (pmx layout: obs -> actions)."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    obs_dim = int(bundle.obs_mean.shape[0])
    act_dim = int(bundle.layers[-1][1].shape[0])
    inits = [numpy_helper.from_array(np.asarray(bundle.obs_mean, np.float32), "obs_mean"),
             numpy_helper.from_array(np.asarray(bundle.obs_std, np.float32), "obs_std")]
    nodes = [helper.make_node("Sub", ["obs", "obs_mean"], ["obs_centred"]),
             helper.make_node("Div", ["obs_centred", "obs_std"], ["x0"])]
    mlp_nodes, mlp_inits = _mlp_nodes(bundle, "x0", helper, numpy_helper)
    graph = helper.make_graph(
        nodes + mlp_nodes, "pmx_policy",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", obs_dim])],
        [helper.make_tensor_value_info("actions", TensorProto.FLOAT, ["batch", act_dim])],
        initializer=inits + mlp_inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="pmx")
    model.ir_version = 8   # readable by onnxruntime >= 1.10 and by most deployment runtimes
    helper.set_model_props(model, metadata(bundle))
    onnx.checker.check_model(model)
    return model


def build_beyondmimic_model(bundle: PolicyBundle, reference: dict[str, np.ndarray], run_path: str = "",
                            motion: str = "", motion_sha256: str = "", joint_order=None, layout: str = "beyondmimic",
                            file_terms=None):
    """The BeyondMimic-layout ModelProto: ``(obs, time_step) -> (actions, reference at time_step)``.

    ``reference``: ``pmx.rl.bundle.tracked_reference`` arrays of the clip (T frames, tracked bodies).
    ``joint_order``: the joints' order in the file (``joint_names``, the per-joint metadata, the
    observation's per-joint terms, ``actions``, ``joint_pos`` / ``joint_vel``), any permutation of the
    bundle's; default the bundle's (MuJoCo's). The graph's first Gather and the last layer's columns
    absorb it, so the network computes exactly what it computes in the bundle's order.

    ``layout="holosoma"``: the same graph for holosoma-inference's ``WholeBodyTrackingPolicy``: ``obs``
    in its term order (``holosoma_term_order``; a term it cannot build is an error naming it), the
    output ``ref_quat_xyzw`` added (the anchor's reference orientation, x y z w), every metadata value
    JSON (``holosoma_metadata``), joints in the bundle's order (holosoma's). ``file_terms`` overrides
    the term order the graph expects (tests: a file whose inputs are in another order than its
    metadata says)."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    if layout not in ("beyondmimic", "holosoma"):
        raise ValueError(f"unknown deployment layout {layout!r} (beyondmimic or holosoma)")
    holosoma = layout == "holosoma"
    if int(bundle.meta.get("observation_history", 0)):
        raise ValueError(f"a policy with PBHC's actor observation (proprioception with history and the motion "
                         f"phase) has no {layout}-layout file: export the pmx format (policy.onnx)")
    if holosoma and joint_order is not None:
        raise ValueError("the holosoma layout takes the joints in the bundle's order (holosoma's g1-29dof "
                         "dof_names, the G1 SDK's): no joint order")
    terms = list(bundle.meta["observation_terms"])
    if holosoma:
        order = holosoma_term_order(terms)   # first: a policy holosoma cannot feed is refused by name
        file_terms = order if file_terms is None else file_terms
    obs_dim = int(bundle.obs_mean.shape[0])
    if observations.layout(terms)[-1][2] != obs_dim:
        raise ValueError(f"bundle observation terms {terms} do not add up to its {obs_dim} inputs")
    act_dim = int(bundle.layers[-1][1].shape[0])
    t_total = int(reference["joint_pos"].shape[0])
    perm = joint_permutation(bundle.meta["joint_names"], joint_order)
    if act_dim != len(perm):
        raise ValueError(f"the bundle has {act_dim} actions and {len(perm)} joint names")
    inits = [numpy_helper.from_array(beyondmimic_to_pmx_index(terms, perm, file_terms), "obs_layout/index"),
             numpy_helper.from_array(np.asarray(bundle.obs_mean, np.float32), "obs_mean"),
             numpy_helper.from_array(np.asarray(bundle.obs_std, np.float32), "obs_std"),
             numpy_helper.from_array(np.array([t_total - 1], np.float32), "time_step/last"),
             numpy_helper.from_array(np.array([1], np.int64), "time_step/shape")]
    nodes = [helper.make_node("Gather", ["obs", "obs_layout/index"], ["obs_pmx"], axis=1, name="obs_layout"),
             helper.make_node("Sub", ["obs_pmx", "obs_mean"], ["obs_centred"]),
             helper.make_node("Div", ["obs_centred", "obs_std"], ["x0"]),
             # BeyondMimic: time_step.long().squeeze(-1) clamped to at most T-1. Clamping the float
             # first and truncating after gives the same index (Min on integers needs opset 12).
             helper.make_node("Min", ["time_step", "time_step/last"], ["time_step/clamped"]),
             helper.make_node("Cast", ["time_step/clamped"], ["time_step/int"], to=TensorProto.INT64),
             helper.make_node("Reshape", ["time_step/int", "time_step/shape"], ["time_step/index"])]
    mlp_nodes, mlp_inits = _mlp_nodes(bundle, "x0", helper, numpy_helper, out_perm=perm)
    nodes += mlp_nodes
    inits += mlp_inits
    outputs = [helper.make_tensor_value_info("actions", TensorProto.FLOAT, [1, act_dim])]
    tables = {name: np.asarray(reference[name], np.float32)[:, perm] if name in ("joint_pos", "joint_vel")
              else np.asarray(reference[name], np.float32) for name in BEYONDMIMIC_OUTPUTS[1:]}
    if holosoma:
        tables["ref_quat_xyzw"] = R.wxyz_to_xyzw(tables["body_quat_w"][:, g1.TRACKED_BODIES.index(g1.ANCHOR_BODY)])
    for name, table in tables.items():
        table = np.ascontiguousarray(table, np.float32)
        inits.append(numpy_helper.from_array(table, f"motion/{name}"))
        nodes.append(helper.make_node("Gather", [f"motion/{name}", "time_step/index"], [name], axis=0, name=f"motion_{name}"))
        outputs.append(helper.make_tensor_value_info(name, TensorProto.FLOAT, [1, *table.shape[1:]]))
    graph = helper.make_graph(
        nodes, f"pmx_policy_{layout}",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, [1, obs_dim]),
         helper.make_tensor_value_info("time_step", TensorProto.FLOAT, [1, 1])],
        outputs, initializer=inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", BEYONDMIMIC_OPSET)], producer_name="pmx")
    model.ir_version = BEYONDMIMIC_IR_VERSION
    helper.set_model_props(model, holosoma_metadata(bundle, run_path, t_total, motion, motion_sha256) if holosoma
                           else beyondmimic_metadata(bundle, run_path, t_total, motion, motion_sha256, joint_order))
    onnx.checker.check_model(model)
    return model


# ------------------------------------------------------------------------------------ the clip
def run_reference(bundle: PolicyBundle, source: str, motion_file=None, input_fps: float | None = None,
                  clip: str | None = None) -> tuple[dict[str, np.ndarray], str, str]:
    """The clip a bundle was trained on, as ``(tracked reference arrays, motion path, motion sha256)``.

    From the bundle's record when it has one (a given ``motion_file`` must then be the recorded
    file); else from ``motion_file``, loaded as training loads it (resampled to the control rate),
    checked against the bundle's ``motion_sha256`` when recorded and its frame count."""

    m = bundle.meta
    if m.get("library") is not None:
        return library_clip_reference(bundle, source, motion_file, input_fps, clip)
    if clip is not None:
        raise ValueError(f"{source}: --clip {clip!r}: this is a single-clip run (motion {m.get('motion')!r}); "
                         "--clip selects a clip of a motion-library run")
    recorded_sha = str(m.get("motion_sha256", ""))
    fps = 1.0 / float(m["ctrl_dt"])
    if motion_file is not None:
        sha = file_sha256(motion_file)
        if recorded_sha and sha != recorded_sha:
            raise ValueError(f"{motion_file}: not the run's motion (SHA-256 {sha[:12]}..., the bundle records "
                             f"{recorded_sha[:12]}... for {m.get('motion')!r})")
        motion = load_motion(motion_file, fps=input_fps, target_fps=fps)
        ref = tracked_reference(motion, motion.body_names)
        if bundle.reference is not None:
            same = all(np.allclose(ref[k], bundle.reference[k], atol=1e-5) for k in ref
                       if ref[k].shape == bundle.reference[k].shape)
            if not same or ref["joint_pos"].shape != bundle.reference["joint_pos"].shape:
                raise ValueError(f"{motion_file}: differs from the clip recorded in {source} (input fps?)")
        t_bundle = int(np.asarray(bundle.o_ref).shape[0])
        if t_bundle and ref["joint_pos"].shape[0] != t_bundle:
            raise ValueError(f"{motion_file}: {ref['joint_pos'].shape[0]} frames at {fps:g} fps, the run was trained "
                             f"on {t_bundle} (another clip, or a wrong --input-fps?)")
        return ref, str(Path(motion_file).resolve()), sha
    if bundle.reference is not None:
        return dict(bundle.reference), str(m.get("motion", "")), recorded_sha
    raise ValueError(f"{source}: the bundle does not record its clip (written before pmx recorded it); pass "
                     f"--motion FILE (the run trained on {m.get('motion')!r}; --input-fps for a .csv)")


def library_clip_reference(bundle: PolicyBundle, source: str, motion_file=None, input_fps: float | None = None,
                           clip: str | None = None) -> tuple[dict[str, np.ndarray], str, str]:
    """The clip ``clip`` (default: the library's first) of a bundle that records its motion library
    (``policy.json["library"]``): from the bundle's ``reference/*`` when that is the clip, else
    loaded from ``motion_file`` or the clip's recorded source and checked against the clip's content
    hash (``pmx.motion.library.clip_hashes``: this one or the older one)."""

    m = bundle.meta
    clips = m["library"]["clips"]
    names = [c["name"] for c in clips]
    name = names[0] if clip is None else clip
    if name not in names:
        raise ValueError(f"{source}: --clip {clip!r} is not a clip of the run's motion library; its "
                         f"{len(names)} clips: {', '.join(names)}")
    entry = clips[names.index(name)]
    src = str(entry.get("source", ""))
    if motion_file is None and bundle.reference is not None and m.get("reference_clip", names[0]) == name:
        return dict(bundle.reference), src, file_sha256(src) if src and Path(src).is_file() else ""
    path = motion_file if motion_file is not None else src
    if not path or not Path(path).is_file():
        raise ValueError(f"{source}: clip {name!r} is not stored in the bundle and its recorded source "
                         f"{src!r} is not here; pass --motion FILE (the clip's file)")
    fps = 1.0 / float(m["ctrl_dt"])
    motion = load_motion(path, fps=input_fps if input_fps is not None else m.get("input_fps"), target_fps=fps)
    if entry.get("sha256") and entry["sha256"] not in clip_hashes(motion):
        raise ValueError(f"{path}: not the run's clip {name!r} (its content hash differs from the one recorded "
                         f"in {source}; another file, or a wrong --input-fps?)")
    return tracked_reference(motion, motion.body_names), str(Path(path).resolve()), file_sha256(path)


def _bundle_dir(p: Path) -> Path:
    return p / "policy" if (p / "policy" / "policy.json").is_file() else p


def export_onnx(run_or_bundle, out: Path | None = None, fmt: Format = "pmx", motion=None,
                input_fps: float | None = None, clip: str | None = None, joint_order=None) -> Path:
    """Write ``policy.onnx`` (``fmt="pmx"``), ``policy_beyondmimic.onnx`` (``fmt="beyondmimic"``,
    joints in ``joint_order``, default the bundle's) or ``policy_holosoma.onnx`` (``fmt="holosoma"``:
    the BeyondMimic graph in holosoma-inference's layout), by default beside the bundle's files, and
    return its path."""
    import onnx

    if fmt not in FORMATS:
        raise ValueError(f"unknown ONNX format {fmt!r} ({', '.join(FORMATS)})")
    if fmt != "beyondmimic" and joint_order is not None:
        raise ValueError("a joint order belongs to the beyondmimic format")
    in_memory = isinstance(run_or_bundle, PolicyBundle)
    bundle = run_or_bundle if in_memory else load_bundle(Path(run_or_bundle))
    if out is None:
        if in_memory:
            raise ValueError("export_onnx of an in-memory bundle needs an output path")
        out = _bundle_dir(Path(run_or_bundle)) / FILE_NAMES[fmt]
    out = Path(out)
    if fmt == "pmx":
        model = build_model(bundle)
    else:
        source = "bundle" if in_memory else str(_bundle_dir(Path(run_or_bundle)))
        if fmt == "holosoma":   # refused before the clip is looked for
            try:
                holosoma_term_order(bundle.meta["observation_terms"])
            except ValueError as e:
                raise ValueError(f"{source}: {e}") from None
        ref, motion_path, sha = run_reference(bundle, source, motion, input_fps, clip)
        run_path = "" if in_memory else str(Path(run_or_bundle).resolve())
        model = build_beyondmimic_model(bundle, ref, run_path, motion_path, sha, joint_order, layout=fmt)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".onnx.tmp")
    onnx.save(model, str(tmp))
    tmp.replace(out)
    return out


@dataclasses.dataclass(frozen=True)
class ExportArgs:
    """The command's options (tyro; ``--help`` shows the docstrings)."""
    run: Annotated[tyro.conf.Positional[str], tyro.conf.arg(metavar="RUN")]
    """run directory (or its policy/ folder)"""
    format: Format = inspect.signature(export_onnx).parameters["fmt"].default
    """pmx: obs -> actions (policy.onnx); beyondmimic: motion_tracking_controller's layout with the clip baked in (policy_beyondmimic.onnx); holosoma: holosoma-inference's WholeBodyTrackingPolicy layout of the same graph (policy_holosoma.onnx)"""
    out: Annotated[str | None, tyro.conf.arg(
        metavar="FILE", help_behavior_hint="(default: RUN/policy/policy.onnx, policy_beyondmimic.onnx or policy_holosoma.onnx)")] = None
    """ONNX file to write"""
    motion: Annotated[str | None, tyro.conf.arg(metavar="FILE")] = None
    """beyondmimic: the run's motion file, for bundles that do not record their clip"""
    input_fps: OptionalPositiveFloat = None
    """frame rate of a .csv --motion"""
    clip: Annotated[str | None, tyro.conf.arg(metavar="NAME", help_behavior_hint="(default: the library's first clip)")] = None
    """beyondmimic: the clip of a motion-library run to bake in, named as policy.json's library lists it"""
    joint_order: Annotated[str | None, tyro.conf.arg(metavar="NAMES", help_behavior_hint="(default: the bundle's, MuJoCo's)")] = None
    """beyondmimic: the file's joint order, comma-separated joint names (each of the bundle's joints once)"""


PROG = "python -m pmx.rl.onnx_export"


def parse(argv=None) -> ExportArgs:
    """The command's options; a bad value: tyro's message naming the flag, SystemExit(2)."""
    return tyro.cli(ExportArgs, args=argv, prog=PROG, description=__doc__)


def main(argv=None) -> int:
    args = parse(argv)
    try:
        import onnx  # noqa: F401
    except ImportError:
        print("error: the onnx package is not installed (pip install onnx)", file=sys.stderr)
        return 2
    if args.format == "pmx" and (args.motion or args.clip or args.joint_order):
        print("error: --motion, --clip and --joint-order belong to --format beyondmimic", file=sys.stderr)
        return 2
    if args.format == "holosoma" and args.joint_order:
        print("error: --joint-order belongs to --format beyondmimic (holosoma takes the G1 SDK's joint order)",
              file=sys.stderr)
        return 2
    order = [n.strip() for n in args.joint_order.split(",")] if args.joint_order else None
    try:
        path = export_onnx(args.run, args.out, args.format, args.motion, args.input_fps, args.clip, order)
    except (FileNotFoundError, ValueError, MotionFileError, g1_assets.AssetError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
