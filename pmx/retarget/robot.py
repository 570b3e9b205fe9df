"""The G1 as placo sees it: a kinematics-only copy of pmx's ``train`` scene, and joint bookkeeping.

placo 0.10 reads MJCF (``placo.Flags.mjcf``) but refuses a frame name that two frames share, and the
upstream G1 has a body *and* a site named ``pelvis``; its meshes also make loading take seconds.
``placo_mjcf()`` therefore writes a derived copy of the generated scene
(``pmx.g1.scene.scene_path("train")``, the model the simulator and ``pmx.motion.kinematics``
use, so FK agrees to machine precision): the ``pelvis`` site renamed ``pelvis_site``, geoms, meshes,
actuators, sensors and contact pairs removed (inertias kept). It lives in the pmx cache, keyed by
the scene's content hash.

placo's configuration ``q`` is pinocchio's: ``q[0:3]`` root position, ``q[3:7]`` root quaternion
**x y z w**, then the hinges at ``get_joint_offset(name)``. This module converts to pmx's
convention (w x y z, joints in ``pmx.g1.constants.JOINT_NAMES`` order) at its boundary.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from pmx import rotations
from pmx.g1 import constants as g1, description as g1_assets, scene as g1_scene

RENAMED_SITES = {"pelvis": "pelvis_site"}
FORMAT_VERSION = "1"  # bump when _strip changes (part of the cache key)
_STRIP_TOP = ("asset", "actuator", "sensor", "contact", "keyframe", "equality", "tendon")


def _strip(xml_text: str) -> str:
    root = ET.fromstring(xml_text)
    for tag in _STRIP_TOP:
        for el in root.findall(tag):
            root.remove(el)
    for parent in root.iter():
        for child in list(parent):
            if child.tag in ("geom", "light", "camera"):
                parent.remove(child)
            elif child.tag == "site" and child.get("name") in RENAMED_SITES:
                child.set("name", RENAMED_SITES[child.get("name")])
            elif child.tag == "body" and any(
                    j.tag == "freejoint" or (j.tag == "joint" and j.get("type") == "free") for j in child):
                # MuJoCo's free-joint qpos is the body pose itself; pinocchio would add body pos.
                child.attrib.pop("pos", None)
                child.attrib.pop("quat", None)
    for comp in root.findall("compiler"):
        comp.attrib.pop("meshdir", None)
    return ET.tostring(root, encoding="unicode")


def placo_mjcf(source: Path | None = None) -> Path:
    """Path of the kinematics-only G1 MJCF for placo (derived from ``source``, default the pmx
    ``train`` scene), written on first use into ``<pmx cache>/retarget/``."""
    if source is None:
        source = g1_scene.scene_path("train")
    source = Path(source)
    if not source.is_file():
        raise FileNotFoundError(f"{source}: G1 MJCF not found")
    text = source.read_text()
    digest = hashlib.sha256((FORMAT_VERSION + text).encode()).hexdigest()[:16]
    out = g1_assets.cache_root() / "retarget" / f"g1_placo_{digest}.xml"
    if not out.is_file():
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(f".{out.name}.tmp{os.getpid()}")
        tmp.write_text(_strip(text))
        tmp.replace(out)
    return out


@contextlib.contextmanager
def _quiet_stdout():
    import sys

    sys.stdout.flush()
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, io.UnsupportedOperation):  # captured streams (pytest)
        yield
        return
    saved = os.dup(fd)
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), fd)
        try:
            yield
        finally:
            os.dup2(saved, fd)
            os.close(saved)


def load_robot(path: Path | None = None):
    """A ``placo.RobotWrapper`` of the G1 (collisions ignored), quietly."""
    import placo

    path = placo_mjcf() if path is None else Path(path)
    with _quiet_stdout():  # placo prints "Loading model: ..." from C++
        robot = placo.RobotWrapper(str(path), placo.Flags.mjcf | placo.Flags.ignore_collisions)
    missing = [n for n in g1.JOINT_NAMES if n not in list(robot.joint_names())]
    if missing:
        raise ValueError(f"{path}: the model lacks the G1 joints {missing}")
    return robot


class G1Robot:
    """A placo G1 with pmx-convention accessors (root w x y z, joints in ``JOINT_NAMES`` order)."""

    def __init__(self, path: Path | None = None):
        self.path = placo_mjcf() if path is None else Path(path)
        self.robot = load_robot(self.path)
        self.q_index = np.asarray([self.robot.get_joint_offset(n) for n in g1.JOINT_NAMES])
        model = self.robot.model
        # Pinocchio's limits are indexed by q (7 root entries first).
        self.lower = np.asarray(model.lowerPositionLimit)[self.q_index].copy()
        self.upper = np.asarray(model.upperPositionLimit)[self.q_index].copy()
        self.frames = set(self.robot.frame_names())

    # ----------------------------------------------------------------------------------------------
    def set_configuration(self, root_pos, root_quat_wxyz, joint_pos) -> None:
        q = np.array(self.robot.state.q)
        q[0:3] = root_pos
        q[3:7] = rotations.wxyz_to_xyzw(rotations.quat_normalize(np.asarray(root_quat_wxyz, float)))
        q[self.q_index] = joint_pos
        self.robot.state.q = q
        self.robot.update_kinematics()

    def configuration(self):
        """(root_pos (3,), root_quat (4,) w x y z, joint_pos (29,)) of the current state."""
        q = np.asarray(self.robot.state.q)
        quat = rotations.quat_canonical(rotations.xyzw_to_wxyz(q[3:7]))
        return q[0:3].copy(), quat, q[self.q_index].copy()

    def frame_pose(self, name: str) -> np.ndarray:
        """4x4 world transform of frame ``name`` (a body or site of the model)."""
        if name not in self.frames:
            raise KeyError(f"{self.path}: no frame named {name!r}")
        return np.asarray(self.robot.get_T_world_frame(name))

    def frame_poses(self, names) -> np.ndarray:
        return np.stack([self.frame_pose(n) for n in names])

    def trajectory_poses(self, root_pos, root_quat, joint_pos, names) -> np.ndarray:
        """(T, F, 4, 4) world transforms of frames ``names`` along a trajectory (offline helper)."""
        out = np.empty((len(joint_pos), len(names), 4, 4))
        for t in range(len(joint_pos)):
            self.set_configuration(root_pos[t], root_quat[t], joint_pos[t])
            out[t] = self.frame_poses(names)
        return out

    def rest_poses(self, names) -> np.ndarray:
        """Frame transforms (F, 4, 4) at the zero configuration with the root at the origin."""
        self.set_configuration(np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(g1.NUM_JOINTS))
        return self.frame_poses(names)
