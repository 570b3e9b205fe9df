"""``BodyModel``: one interface over the built-in skeleton and a user's SMPL model file.

    body = BodyModel.builtin(height=1.70)           # no licence-bound file needed; no mesh
    body = BodyModel.from_file("SMPL_NEUTRAL.pkl")  # full SMPL: shape + pose blend shapes, LBS mesh
    posed = body.forward(global_orient, body_pose, transl, betas)   # Posed(joints, rotations, ...)

Frames and units follow ``pmx.body.kinematics``: parameters are SMPL's (axis-angle, metres, the rest
pose in SMPL's canonical y-up frame), batched over any leading axes, numpy or jax (jit-able: the
model arrays enter as constants). ``forward`` of a file model returns ``vertices`` (..., V, 3) by
linear blend skinning

    v_shaped = v_template + shapedirs . betas,         J = J_regressor v_shaped,
    v_posed  = v_shaped + posedirs . (R_1..23 - I),    v = sum_k w_vk G_k(J, R) [v_posed; 1]

and the joints of SMPL's regressor. The built-in model ignores ``betas`` (shape enters only through
its ``height``) and has no mesh (``vertices`` is None).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pmx.body import kinematics, skeleton
from pmx.body.kinematics import Posed
from pmx.body.smpl_model import SmplArrays, load_smpl_file
from pmx.body.smpl_tree import NUM_JOINTS
from pmx.xp import xp_of


@dataclass(frozen=True, eq=False)
class BodyModel:
    rest: np.ndarray                 # (24, 3) rest joints (built-in) or those of betas = 0 (file)
    builtin_height: float | None = None
    smpl: SmplArrays | None = None

    @classmethod
    def builtin(cls, height: float = skeleton.DEFAULT_HEIGHT_M) -> "BodyModel":
        """Anthropometric skeleton of ``height`` m (``skeleton.rest_joints``); betas are ignored."""
        return cls(rest=skeleton.rest_joints(height), builtin_height=float(height))

    @classmethod
    def from_rest(cls, rest, height: float) -> "BodyModel":
        """A skeleton-only model with given rest joints (24, 3) (canonical frame), e.g. a BVH's own."""
        rest = np.asarray(rest, dtype=np.float64)
        if rest.shape != (NUM_JOINTS, 3) or not np.all(np.isfinite(rest)):
            raise ValueError(f"rest joints must be finite (24, 3), got {rest.shape}")
        return cls(rest=rest, builtin_height=float(height))

    @classmethod
    def from_file(cls, path) -> "BodyModel":
        """SMPL model from the official ``.pkl`` or an ``.npz`` with the same arrays (see smpl_model)."""
        arrays = load_smpl_file(path)
        rest = arrays.J_regressor @ arrays.v_template
        return cls(rest=rest, smpl=arrays)

    # -- properties ---------------------------------------------------------------------------
    @property
    def has_mesh(self) -> bool:
        return self.smpl is not None

    @property
    def faces(self) -> np.ndarray | None:
        return None if self.smpl is None else self.smpl.faces

    @property
    def num_betas(self) -> int:
        return 0 if self.smpl is None else self.smpl.num_betas

    @property
    def name(self) -> str:
        if self.smpl is None:
            return f"builtin({self.builtin_height:.3f} m)"
        return f"smpl({self.smpl.source})"

    def height(self, betas=None) -> float:
        """Standing height (m): the built-in height, or the vertical extent of the shaped template."""
        if self.smpl is None:
            return float(self.builtin_height)
        v = self.shaped_vertices(betas)
        return float(v[..., 1].max() - v[..., 1].min())

    # -- shape --------------------------------------------------------------------------------
    def _betas(self, betas, xp, dtype):
        nb = self.num_betas
        if betas is None:
            return xp.zeros((nb,), dtype=dtype)
        betas = xp.asarray(betas, dtype=dtype)
        if betas.shape[-1] > nb:
            if xp is np and np.any(betas[..., nb:] != 0):
                raise ValueError(f"{betas.shape[-1]} betas given, the model file has {nb} shape directions")
            betas = betas[..., :nb]
        return betas

    def shaped_vertices(self, betas=None):
        """(..., V, 3) template vertices with shape blend shapes, rest pose (file models only)."""
        if self.smpl is None:
            raise ValueError("the built-in body model has no mesh; load an SMPL file with BodyModel.from_file")
        xp = xp_of(betas) if betas is not None else np
        dtype = betas.dtype if betas is not None and hasattr(betas, "dtype") and betas.dtype.kind == "f" else np.float64
        b = self._betas(betas, xp, dtype)
        sd = xp.asarray(self.smpl.shapedirs[..., : b.shape[-1]], dtype=dtype)
        return xp.asarray(self.smpl.v_template, dtype=dtype) + xp.einsum("vcb,...b->...vc", sd, b)

    def rest_joints(self, betas=None):
        """Rest joints (24, 3) (or (..., 24, 3) for batched betas), SMPL canonical frame, m."""
        if self.smpl is None:
            return self.rest.copy()
        v = self.shaped_vertices(betas)
        xp = xp_of(v)
        return xp.einsum("jv,...vc->...jc", xp.asarray(self.smpl.J_regressor, dtype=v.dtype), v)

    # -- posing -------------------------------------------------------------------------------
    def forward(self, global_orient, body_pose, transl, betas=None) -> Posed:
        """Pose the body: ``Posed(joints (...,24,3), rotations, transforms, vertices or None)``."""
        xp = xp_of(global_orient, body_pose, transl)
        local = kinematics.pose_to_mats(global_orient, body_pose)
        if self.smpl is None:
            rest = xp.asarray(self.rest, dtype=local.dtype)
            return kinematics.forward_kinematics_mats(local, rest, transl)
        dtype = local.dtype
        b = self._betas(betas, xp, dtype)
        s = self.smpl
        shaped = xp.asarray(s.v_template, dtype=dtype) + xp.einsum(
            "vcb,...b->...vc", xp.asarray(s.shapedirs[..., : b.shape[-1]], dtype=dtype), b)
        J = xp.einsum("jv,...vc->...jc", xp.asarray(s.J_regressor, dtype=dtype), shaped)
        eye = xp.eye(3, dtype=dtype)
        feat = (local[..., 1:, :, :] - eye).reshape(local.shape[:-3] + (9 * (NUM_JOINTS - 1),))
        v_posed = shaped + xp.einsum("vck,...k->...vc", xp.asarray(s.posedirs, dtype=dtype), feat)
        posed = kinematics.forward_kinematics_mats(local, J, transl)
        A = xp.einsum("vk,...kij->...vij", xp.asarray(s.weights, dtype=dtype), posed.transforms[..., :3, :])
        verts = xp.einsum("...vij,...vj->...vi", A[..., :3], v_posed) + A[..., 3]
        return posed._replace(vertices=verts)

    def describe(self) -> dict:
        d = {"body_model": self.name, "has_mesh": self.has_mesh}
        if self.smpl is not None:
            d.update(num_vertices=self.smpl.num_vertices, num_betas=self.num_betas)
        return d


def default_body_model(height: float | None = None, path=None) -> BodyModel:
    """A file model when ``path`` is given, else the built-in skeleton of ``height`` (default 1.70 m)."""
    if path is not None:
        return BodyModel.from_file(Path(path))
    return BodyModel.builtin(skeleton.DEFAULT_HEIGHT_M if height is None else height)
