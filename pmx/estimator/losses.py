"""Training objective of FRAPPE++ (paper Eq. frappe_loss), pure jax over a batch of windows.

``L = w_pose L_pose + w_3d L_3d + w_2d L_2d + w_trans L_trans + w_contact L_contact`` with, per valid
frame of the window (frames beyond a sequence's end are masked out):

* ``L_pose``: mean squared error of the 24 joint rotation matrices (a smooth, unique stand-in for the
  axis-angle MSE of FRAPPE), plus the squared error of the 10 betas and of the height (m).
* ``L_3d``: mean squared error (m^2) of the first 22 joints after pelvis alignment (root-relative).
* ``L_2d``: the orthographic term along the camera axis: root-relative joint errors projected onto
  the plane perpendicular to the camera's viewing direction ``cam_axis`` (unit, world frame).
* ``L_trans``: mean squared error (m^2) of the global translation.
* ``L_contact``: squared height error (m^2) of the joints that the ground truth labels in contact,
  summed and divided by the number of contacts (the vertical whole-body contact constraint).

A prediction equal to the ground truth gives exactly zero.
"""

from __future__ import annotations

import jax.numpy as jnp

from pmx.body.smpl_tree import BODY22
from pmx.estimator.config import LossConfig
from pmx.estimator.regressor import body_joints, decode


def _masked_mean(x, w):
    """Mean of ``x`` (B, L, ...) over everything, frames weighted by ``w`` (B, L)."""
    per_frame = x.reshape(x.shape[:2] + (-1,)).mean(axis=-1)
    return (per_frame * w).sum() / jnp.maximum(w.sum(), 1.0)


def loss_terms(theta, batch: dict, stats: dict, body=None) -> tuple[dict, dict]:
    """Unweighted loss terms and the decoded prediction of one batch.

    Args:
      theta: (B, L, PARAM_DIM) regressor output.
      batch: ``rotmats`` (B, L, 24, 3, 3), ``betas`` (B, L, 10), ``height`` (B, L), ``transl``
        (B, L, 3), ``joints`` (B, L, 24, 3) world m, ``contact`` (B, L, 24) bool, ``cam_axis`` (B, 3),
        ``frame_valid`` (B, L).
    """
    pred = decode(theta, stats)
    joints = body_joints(pred, body)
    w = batch["frame_valid"].astype(theta.dtype)
    idx = jnp.asarray(BODY22)
    pose = (_masked_mean((pred["rotmats"] - batch["rotmats"]) ** 2, w)
            + _masked_mean((pred["betas"] - batch["betas"]) ** 2, w)
            + _masked_mean((pred["height"] - batch["height"])[..., None] ** 2, w))
    rel_p = joints[..., idx, :] - joints[..., :1, :]
    rel_g = batch["joints"][..., idx, :] - batch["joints"][..., :1, :]
    d = rel_p - rel_g
    j3d = _masked_mean(jnp.sum(d * d, axis=-1), w)
    a = batch["cam_axis"][:, None, None, :]
    d_ortho = d - jnp.sum(d * a, axis=-1, keepdims=True) * a
    j2d = _masked_mean(jnp.sum(d_ortho * d_ortho, axis=-1), w)
    dt = pred["transl"] - batch["transl"]
    trans = _masked_mean(jnp.sum(dt * dt, axis=-1), w)
    c = batch["contact"].astype(theta.dtype) * w[..., None]
    dz = joints[..., 2] - batch["joints"][..., 2]
    contact = jnp.sum(c * dz * dz) / jnp.maximum(c.sum(), 1.0)
    terms = {"pose": pose, "joints": j3d, "joints_2d": j2d, "transl": trans, "contact": contact}
    return terms, dict(pred, joints=joints)


def total_loss(terms: dict, weights: LossConfig):
    return (weights.pose * terms["pose"] + weights.joints * terms["joints"] + weights.joints_2d * terms["joints_2d"]
            + weights.transl * terms["transl"] + weights.contact * terms["contact"])
