"""Foot contacts and the pressure offset of a motion that has no measured pressure.

Contact of a foot at frame t (the rule of ``pmx.contact_rule``, shared with the human side): its
lowest sole point (lowest sole-sphere centre minus the sphere radius) is at most ``height_threshold``
above the *ground height*, AND the horizontal speed of that lowest sphere is at most
``speed_threshold``. The ground height is the lowest sole point over the
whole clip (both feet), not z = 0: retargeted clips are often not ground-calibrated for pmx's sole
spheres (a clip floating 2 cm or sunk 1 cm would otherwise lose or gain every contact). Its value is
recorded in the metadata.

Loads: double support splits the body weight by the whole-body CoM (MuJoCo ``subtree_com`` of the
root) projected, in the ground plane, onto the segment from the left sole centre to the right sole
centre: the right foot carries the fraction ``s`` (clipped to [0.01, 0.99]), the left ``1 - s``.
Single support puts all the load on the contact foot, flight none (``pmx.contact_rule``). The offset is always
``pmx.pressure.pressure_offset(phi_left, phi_right)`` of these loads: ~0 left only, ~1 right only,
(0, 1) both, 2 airborne.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from pmx import contact_rule, finite_diff, pressure
from pmx.contact_rule import loads_from_contacts, right_share_from_com
from pmx.motion import kinematics
from pmx.g1 import constants as g1


@dataclasses.dataclass(frozen=True)
class ContactConfig:
    height_threshold: float = contact_rule.HEIGHT_THRESHOLD_M   # m above the clip's ground height
    speed_threshold: float = contact_rule.SPEED_THRESHOLD_MPS   # m/s, horizontal speed of the lowest sole sphere
    share_clip: tuple[float, float] = contact_rule.SHARE_CLIP


def foot_contact_from_soles(sole_pos_w, fps: float, cfg: ContactConfig = ContactConfig()):
    """(T, 2) bool contacts [left, right] from sole-sphere centres (T, 2, 4, 3), and the ground height."""
    sole = np.asarray(sole_pos_w, dtype=np.float64)
    bottom = kinematics.sole_bottom_height(sole)          # (T, 2)
    ground = float(bottom.min())
    speed = np.linalg.norm(finite_diff.velocity(sole[..., :2], fps), axis=-1)  # (T, 2, 4)
    lowest = np.argmin(sole[..., 2], axis=-1)              # (T, 2)
    lowest_speed = np.take_along_axis(speed, lowest[..., None], axis=-1)[..., 0]
    contact = contact_rule.planted(bottom - ground, lowest_speed, cfg.height_threshold, cfg.speed_threshold)
    return contact, ground


def derive_contacts(sole_pos_w, com_w, fps: float, cfg: ContactConfig = ContactConfig(),
                    foot_contact=None):
    """Contacts, pressure offset and the metadata that documents them.

    ``foot_contact`` (T, 2), when given, is used instead of the geometric contacts (the offset is then
    derived from it). Returns ``(foot_contact (T,2) bool, pressure_offset (T,) float32, metadata)``.
    """
    contact, ground = foot_contact_from_soles(sole_pos_w, fps, cfg)
    if foot_contact is not None:
        contact = np.asarray(foot_contact, dtype=bool)
    share = right_share_from_com(com_w, sole_pos_w, cfg.share_clip)
    phi_l, phi_r = loads_from_contacts(contact, share)
    offset = pressure.pressure_offset(phi_l, phi_r).astype(np.float32)
    meta = {
        "pressure_source": "geometry",
        "contact_height_threshold_m": cfg.height_threshold,
        "contact_speed_threshold_mps": cfg.speed_threshold,
        "contact_ground_height_m": ground,
        "contact_ground_reference": "lowest sole point over the clip",
        "double_support_split": "CoM (subtree_com of root) projected on left->right sole centres, "
                                f"clipped to [{cfg.share_clip[0]}, {cfg.share_clip[1]}]",
    }
    return contact, offset, meta


def derive_missing_contacts(fps: float, arrays: dict, metadata: dict, model=None):
    """Fill ``pressure_offset`` / ``foot_contact`` missing from a loaded file's ``arrays`` (bodies in
    ``g1.BODY_NAMES`` order, joints in ``g1.JOINT_NAMES`` order) from FK of its root + joints."""
    arrays = dict(arrays)
    metadata = dict(metadata)
    root = g1.BODY_NAMES.index(g1.ROOT_BODY)
    qpos = kinematics.make_qpos(arrays["body_pos_w"][:, root], arrays["body_quat_w"][:, root],
                                arrays["joint_pos"], model)
    kin = kinematics.forward_kinematics(qpos, model)
    contact, offset, meta = derive_contacts(kin.sole_pos_w, kin.com_w, fps,
                                          foot_contact=arrays.get("foot_contact"))
    missing = [k for k in ("pressure_offset", "foot_contact") if k not in arrays]
    if "pressure_offset" not in arrays:
        arrays["pressure_offset"] = offset
        metadata.update(meta)
    else:
        metadata.update({k: v for k, v in meta.items() if k.startswith("contact_")})
    arrays.setdefault("foot_contact", contact)
    metadata["derived"] = sorted(set(metadata.get("derived", [])) | set(missing))
    metadata["fk_body_pos_max_error_m"] = float(np.max(np.abs(kin.body_pos_w - arrays["body_pos_w"])))
    return arrays, metadata
