"""The bilateral pressure offset of PressMimic (the only definition in pmx).

    o = (phi_r + k * eps) / (phi_l + phi_r + eps)

left foot only -> ~0, right foot only -> ~1, both feet -> (0, 1) (the right foot's share of the
load), airborne -> exactly k (k = 2 by default). The same function serves the human pressure mat
(per-foot sums of the cells under each foot) and the robot (vertical force of each foot's touch
sensor); it takes numpy or jax arrays of any batch shape.
"""

from __future__ import annotations

from pmx.xp import xp_of

K_AIRBORNE = 2.0
EPS = 1e-6


def pressure_offset(phi_left, phi_right, k: float = K_AIRBORNE, eps: float = EPS):
    """Pressure offset from per-foot loads (any unit; negative loads are treated as zero)."""
    xp = xp_of(phi_left, phi_right)
    phi_left = xp.maximum(xp.asarray(phi_left), 0.0)
    phi_right = xp.maximum(xp.asarray(phi_right), 0.0)
    return (phi_right + k * eps) / (phi_left + phi_right + eps)


def foot_contact(phi_left, phi_right, threshold):
    """Per-foot contact states ``(..., 2)`` [left, right]: load strictly above ``threshold``."""
    xp = xp_of(phi_left, phi_right)
    return xp.stack([xp.asarray(phi_left) > threshold, xp.asarray(phi_right) > threshold], axis=-1)


def offset_from_contacts(contact, k: float = K_AIRBORNE):
    """Offset implied by contact states alone (no magnitudes): 0, 1, 0.5 for double support, k."""
    c = contact.astype(float)
    return pressure_offset(c[..., 0], c[..., 1], k=k)
