"""SMPL regressor: iterative refinement from the mean parameters, and the body-model read-out.

The network state ``theta`` (P = 24*6 + 10 + 1 + 3 = 158 per frame) is, in order:
6D rotations of the 24 joints (SMPL order; joint 0 is ``global_orient``, in pmx's z-up world as
``HumanMotion`` defines it), 10 betas, the body height (normalised by the dataset statistics) and
the global translation (normalised). It starts at the mean (upright rest pose facing +x, zero
betas, mean height and translation) and is refined ``iters`` times:
``theta <- theta + MLP([feature, theta])`` (HMR/FRAPPE-style), the last layer initialised small.

``decode`` turns the state into SMPL quantities (rotation matrices, betas, height m, translation m)
and ``body_joints`` runs forward kinematics (``pmx.body.kinematics``) to world joints (m). The
built-in skeleton takes its shape from the height (it ignores betas); a SMPL model file loaded with
``pmx.body.model.BodyModel.from_file`` takes it from the betas (``rest_joints(betas)``).
"""

from __future__ import annotations

import flax.linen as nn
import jax.numpy as jnp
import numpy as np

from pmx import rotations as rot
from pmx.body.kinematics import forward_kinematics_mats
from pmx.body.skeleton import rest_joints
from pmx.body.smpl_tree import NUM_JOINTS, SMPL_TO_ZUP

NUM_BETAS = 10
POSE_DIM = NUM_JOINTS * 6
PARAM_DIM = POSE_DIM + NUM_BETAS + 1 + 3
_REST_UNIT = rest_joints(1.0)          # the built-in skeleton is linear in height


def mean_params() -> np.ndarray:
    """(PARAM_DIM,) starting state: upright rest pose facing +x, zero betas, mean height/translation."""
    sixd = np.tile(rot.mat_to_6d(np.eye(3)), (NUM_JOINTS, 1))
    sixd[0] = rot.mat_to_6d(SMPL_TO_ZUP)
    return np.concatenate([sixd.ravel(), np.zeros(NUM_BETAS + 1 + 3)]).astype(np.float32)


class Regressor(nn.Module):
    iters: int
    hidden: int

    @nn.compact
    def __call__(self, feat):
        theta = jnp.broadcast_to(jnp.asarray(mean_params(), feat.dtype), feat.shape[:-1] + (PARAM_DIM,))
        l1 = nn.Dense(self.hidden, name="fc1")
        l2 = nn.Dense(self.hidden, name="fc2")
        out = nn.Dense(PARAM_DIM, kernel_init=nn.initializers.normal(1e-3), name="delta")
        for _ in range(self.iters):
            h = nn.gelu(l1(jnp.concatenate([feat, theta], axis=-1)))
            h = nn.gelu(l2(h))
            theta = theta + out(h)
        return theta


def decode(theta, stats) -> dict:
    """Network state (..., PARAM_DIM) -> dict of ``rotmats`` (..., 24, 3, 3), ``sixd`` (..., 24, 6),
    ``betas`` (..., 10), ``height`` (...,) m, ``transl`` (..., 3) m (world)."""
    sixd = theta[..., :POSE_DIM].reshape(theta.shape[:-1] + (NUM_JOINTS, 6))
    betas = theta[..., POSE_DIM:POSE_DIM + NUM_BETAS]
    h_norm = theta[..., POSE_DIM + NUM_BETAS]
    t_norm = theta[..., POSE_DIM + NUM_BETAS + 1:]
    height = stats["height_mean"] + stats["height_std"] * h_norm
    transl = stats["transl_mean"] + stats["transl_std"] * t_norm
    return {"rotmats": rot.sixd_to_mat(sixd), "sixd": sixd, "betas": betas, "height": height, "transl": transl}


def rest_for(body, betas, height):
    """Rest joints (..., 24, 3): from ``body.rest_joints(betas)`` when a SMPL file is loaded, else the
    built-in skeleton scaled to ``height`` (m)."""
    if body is not None and getattr(body, "has_mesh", False):
        return body.rest_joints(betas)
    return jnp.asarray(_REST_UNIT, jnp.asarray(height).dtype) * jnp.asarray(height)[..., None, None]


def body_joints(params: dict, body=None):
    """World joints (..., 24, 3) m of decoded parameters (FK with the translation)."""
    rest = rest_for(body, params["betas"], params["height"])
    return forward_kinematics_mats(params["rotmats"], rest, params["transl"]).joints
