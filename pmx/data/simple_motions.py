"""The bundled generator of simple human motions, in SMPL parameters (no data files needed).

    motion = simple_motion("squat", fps=30, num_frames=None, height=1.70, seed=0)   # HumanMotion

Motions (``MOTIONS``; default durations in brackets): ``stand`` (quiet stance with ankle-strategy
postural sway and breathing, 4 s), ``weight_shift`` (side to side over each foot, 6 s), ``squat``
(two squats to ~90 deg knee flexion, arms forward as counterweight, 6 s), ``walk_in_place``
(alternate foot lifts with the pelvis shifting over the stance foot, 6 s), ``step_forward``
(a few walking steps forward from standing, then standing, 5 s), ``step_turn`` (stepping in place
while turning 180 deg, 6 s), ``single_leg_balance`` (shift onto the left foot, lift the right, hold,
put it back, 6 s), ``hop`` (three two-footed hops with counter-movement, take-off on the toes and
ballistic flight phases, 5 s), ``arm_raise`` (lateral arm raises to above the head, 5 s).

How a motion is made: each motion prescribes local joint rotations over time, composed from
rotations about SMPL's canonical axes (x to the body's left: flexion/extension; y up: twist;
z forward: ab/adduction), within ordinary ranges of motion (hip flexion <= 1.2 rad, knee
flexion <= 1.6 rad, ankle dorsiflexion <= 0.6 rad, plantarflexion <= 0.45 rad, shoulder elevation up
to ~70 deg above horizontal), plus the root's yaw/pitch/roll, which foot supports the body, and the
height of a flight phase. Forward kinematics of the built-in skeleton (``BodyModel.builtin``) then
gives the body at the origin; the root translation is solved so that (1) the lowest sole point
(``pmx.body.feet``) touches z = 0 on supported frames and follows a ballistic arc (g = 9.81) in
flight, and (2) the supporting foot does not slide: frame to frame, the horizontal translation
cancels the motion of the supporting foot's contact centroid (a cumulative sum; no loop over frames).
Finally the clip is centred so the mean foot position is at the origin, facing +x.

Contacts, per-foot loads and the pressure offset come from the synthetic mat model
(``pmx.data.pressure_synth.foot_loads``: sole points within 2 cm of the floor, CoM lever rule),
``contact_source = "geometry"``. A ``seed`` varies amplitudes (+-12 %), rates (+-8 %) and the
postural sway deterministically.
"""

from __future__ import annotations

import numpy as np

from pmx import pressure, rotations
from pmx.body import feet
from pmx.body.mass import center_of_mass
from pmx.body.model import BodyModel
from pmx.body.smpl_tree import JOINT_INDEX, LEFT_FOOT_JOINTS, NUM_JOINTS, RIGHT_FOOT_JOINTS, SMPL_TO_ZUP
from pmx.data.human import HumanMotion
from pmx.data.pressure_synth import PressureSynthConfig, foot_loads

GRAVITY = 9.81
MOTIONS: tuple[str, ...] = ("stand", "weight_shift", "squat", "walk_in_place", "step_forward",
                            "step_turn", "single_leg_balance", "hop", "arm_raise")
DEFAULT_DURATION_S = {"stand": 4.0, "weight_shift": 6.0, "squat": 6.0, "walk_in_place": 6.0,
                      "step_forward": 5.0, "step_turn": 6.0, "single_leg_balance": 6.0, "hop": 5.0,
                      "arm_raise": 5.0}

LEFT, RIGHT, BOTH, FLIGHT = 0, 1, 2, -1
ARM_DOWN = 1.3       # rad below horizontal of a relaxed arm (T-pose arm lowered by ~75 deg)


# ------------------------------------------------------------------------------- rotation helpers

def _axis(a, k):
    v = np.zeros(np.shape(a) + (3,))
    v[..., k] = a
    return rotations.axis_angle_to_mat(v)


def rx(a):
    return _axis(np.asarray(a, dtype=np.float64), 0)


def ry(a):
    return _axis(np.asarray(a, dtype=np.float64), 1)


def rz(a):
    return _axis(np.asarray(a, dtype=np.float64), 2)


def smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def window(t, t0, t1, ramp):
    """1 on [t0 + ramp, t1 - ramp], smooth ramps to 0 at t0 and t1."""
    return smoothstep((t - t0) / ramp) * smoothstep((t1 - t) / ramp)


class _Program:
    """Local rotations per joint (T, 3, 3), root rotation in canonical axes, support and flight."""

    def __init__(self, t: np.ndarray):
        self.t = t
        T = t.shape[0]
        self.local = {}
        self.root = np.broadcast_to(np.eye(3), (T, 3, 3)).copy()
        self.yaw = np.zeros(T)
        self.stance = np.full(T, BOTH, dtype=np.int64)
        self.flight = np.zeros(T)

    def rotate(self, joint: str, R, first: bool = False):
        """Compose R with joint's local rotation (applied after the existing one unless ``first``)."""
        cur = self.local.get(joint, np.broadcast_to(np.eye(3), R.shape).copy())
        self.local[joint] = cur @ R if first else R @ cur


def _relaxed_arms(p: _Program, elbow=0.25, lower=ARM_DOWN):
    p.rotate("left_shoulder", rz(-lower * np.ones_like(p.t)))
    p.rotate("right_shoulder", rz(lower * np.ones_like(p.t)))
    p.rotate("left_elbow", ry(-elbow * np.ones_like(p.t)))
    p.rotate("right_elbow", ry(elbow * np.ones_like(p.t)))


def _sway(p: _Program, rng, amp=0.012):
    """Ankle-strategy postural sway: the straight body pivots about the ankles (feet stay flat)."""
    t = p.t
    pitch = np.zeros_like(t)
    roll = np.zeros_like(t)
    for _ in range(3):
        f = rng.uniform(0.1, 0.5)
        pitch += amp / 3 * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
        roll += 0.6 * amp / 3 * np.sin(2 * np.pi * rng.uniform(0.1, 0.5) * t + rng.uniform(0, 2 * np.pi))
    p.root = rx(pitch) @ rz(roll) @ p.root
    for side in ("left", "right"):
        p.rotate(f"{side}_ankle", rx(-pitch) @ rz(-roll))
    p.rotate("spine2", rx(0.01 * np.sin(2 * np.pi * 0.25 * t)))   # breathing


def _lateral_shift(p: _Program, a):
    """Pelvis moves sideways over the feet (a > 0: towards the right foot), trunk kept upright."""
    for side in ("left", "right"):
        p.rotate(f"{side}_hip", rz(a))
        p.rotate(f"{side}_ankle", rz(-a), first=True)
    p.rotate("spine1", rz(-0.3 * a))


def _leg_lift(p: _Program, side: str, lift, hip=0.55, knee=1.1):
    """Flex hip and knee of one leg by ``lift`` in [0, 1]; the foot stays level, toes slightly down."""
    p.rotate(f"{side}_hip", rx(-hip * lift), first=True)
    p.rotate(f"{side}_knee", rx(knee * lift))
    p.rotate(f"{side}_ankle", rx((hip - knee) * lift + 0.12 * lift))


def _squat_pose(p: _Program, kappa):
    """Feet-flat squat with knee flexion kappa (rad): shin leans 0.4 kappa, pelvis tilts 0.3 kappa."""
    alpha, beta = 0.4 * kappa, 0.3 * kappa
    phi = kappa - alpha
    p.root = rx(beta) @ p.root
    for side in ("left", "right"):
        p.rotate(f"{side}_hip", rx(-(phi + beta)), first=True)
        p.rotate(f"{side}_knee", rx(kappa))
        p.rotate(f"{side}_ankle", rx(-alpha))
    p.rotate("spine2", rx(-0.35 * beta))


# ---------------------------------------------------------------------------------------- motions

def _stand(p, rng, s):
    _relaxed_arms(p)
    _sway(p, rng)


def _weight_shift(p, rng, s):
    _relaxed_arms(p)
    t = p.t
    a = 0.095 * s["amp"] * np.sin(2 * np.pi * 0.25 * s["rate"] * t) * smoothstep(t / 0.8)
    _lateral_shift(p, a)
    _sway(p, rng, amp=0.006)


def _squat(p, rng, s):
    t = p.t
    t0 = 0.5
    period = (t[-1] - 2 * t0) / 2.0
    depth = np.clip(1.45 * s["amp"], 0.0, 1.6)
    inside = (t >= t0) & (t <= t0 + 2 * period)
    kappa = np.where(inside, depth * np.sin(np.pi * (t - t0) / period) ** 2, 0.0)
    _squat_pose(p, kappa)
    raise_ = kappa / 1.6
    p.rotate("left_shoulder", rx(-1.3 * raise_) @ rz(-ARM_DOWN * np.ones_like(t)))
    p.rotate("right_shoulder", rx(-1.3 * raise_) @ rz(ARM_DOWN * np.ones_like(t)))
    p.rotate("left_elbow", ry(-0.2 * np.ones_like(t)))
    p.rotate("right_elbow", ry(0.2 * np.ones_like(t)))


def _lifts(t, period, gap=0.15):
    ph = np.sin(2 * np.pi * t / period)
    left = np.clip((ph - gap) / (1 - gap), 0, None)
    right = np.clip((-ph - gap) / (1 - gap), 0, None)
    return left, right, ph


def _walk_in_place(p, rng, s, turn=0.0):
    _relaxed_arms(p)
    t = p.t
    env = smoothstep(t / 0.6) * smoothstep((t[-1] - t) / 0.6)
    period = 1.2 / s["rate"]
    left, right, ph = _lifts(t, period)
    left, right = left * env * s["amp"], right * env * s["amp"]
    _lateral_shift(p, 0.07 * ph * env)
    _leg_lift(p, "left", np.clip(left, 0, 1), hip=0.6, knee=1.2)
    _leg_lift(p, "right", np.clip(right, 0, 1), hip=0.6, knee=1.2)
    # arms swing opposite to the legs
    p.rotate("left_shoulder", rx(0.25 * (left - right)), first=False)
    p.rotate("right_shoulder", rx(0.25 * (right - left)), first=False)
    p.stance = np.where(left > 0.02, RIGHT, np.where(right > 0.02, LEFT, BOTH))
    if turn:
        p.yaw = turn * smoothstep((t - 0.4) / max(t[-1] - 0.8, 1e-6))


def _step_turn(p, rng, s):
    _walk_in_place(p, rng, s, turn=np.pi)


def _step_forward(p, rng, s):
    _relaxed_arms(p, elbow=0.3)
    t = p.t
    period = 1.1 / s["rate"]
    walking = min(t[-1] - 1.0, 2.25 * period)        # about four steps, ~1.4 m: stays on the mat
    env = smoothstep(t / (0.5 * period)) * smoothstep((walking - t) / (0.5 * period))
    w = 2 * np.pi / period
    A = 0.22 * s["amp"] * env
    hip_l = A * np.sin(w * t)
    hip_r = -hip_l
    cos = np.cos(w * t)
    knee_l = 0.9 * env * np.clip(cos, 0, None) ** 1.5 * s["amp"]
    knee_r = 0.9 * env * np.clip(-cos, 0, None) ** 1.5 * s["amp"]
    for side, h, k in (("left", hip_l, knee_l), ("right", hip_r, knee_r)):
        p.rotate(f"{side}_hip", rx(-h), first=True)
        p.rotate(f"{side}_knee", rx(k))
        p.rotate(f"{side}_ankle", rx(h - k + 0.1 * k))
    p.rotate("left_shoulder", rx(0.8 * hip_r), first=False)
    p.rotate("right_shoulder", rx(0.8 * hip_l), first=False)
    moving = env > 0.05
    p.stance = np.where(moving, np.where(cos < 0, LEFT, RIGHT), BOTH)


def _single_leg_balance(p, rng, s):
    t = p.t
    T_end = t[-1]
    sc = T_end / 6.0
    p.rotate("left_shoulder", rz(-0.9 * np.ones_like(t)))
    p.rotate("right_shoulder", rz(0.9 * np.ones_like(t)))
    shift = window(t, 0.4 * sc, 5.6 * sc, 0.9 * sc)
    lift = window(t, 1.4 * sc, 4.6 * sc, 0.5 * sc) * s["amp"]
    _lateral_shift(p, -0.10 * shift)
    _sway(p, rng, amp=0.008)
    _leg_lift(p, "right", np.clip(lift, 0, 1), hip=0.5, knee=1.0)
    p.stance = np.where(lift > 0.02, LEFT, BOTH)


def _hop(p, rng, s):
    t = p.t
    _relaxed_arms(p)
    cycle = 1.55 / s["rate"]
    prep, push, fly, land = 0.40, 0.15, 0.30 * s["amp"] ** 0.5, 0.40
    tau = np.mod(t - 0.3, cycle)
    active = (t >= 0.3) & (t < 0.3 + 3 * cycle)
    k_max, plantar = 0.8, 0.35
    kappa = np.select(
        [tau < prep, tau < prep + push, tau < prep + push + fly, tau < prep + push + fly + land],
        [k_max * smoothstep(tau / prep), k_max * (1 - smoothstep((tau - prep) / push)), 0.0 * tau,
         0.7 * np.sin(np.pi * np.clip((tau - prep - push - fly) / land, 0, 1))], 0.0)
    toe = np.select(
        [tau < prep, tau < prep + push, tau < prep + push + fly, tau < prep + push + fly + 0.12],
        [0.0 * tau, plantar * smoothstep((tau - prep) / push), plantar + 0.0 * tau,
         plantar * (1 - smoothstep((tau - prep - push - fly) / 0.12))], 0.0)
    kappa, toe = np.where(active, kappa, 0.0), np.where(active, toe, 0.0)
    _squat_pose(p, kappa)
    for side in ("left", "right"):
        p.rotate(f"{side}_ankle", rx(toe))
    flying = active & (tau >= prep + push) & (tau < prep + push + fly)
    tf = np.clip(tau - prep - push, 0, fly)
    p.flight = np.where(flying, 0.5 * GRAVITY * tf * (fly - tf), 0.0)
    # frames just after take-off / before landing whose toes are within the mat's contact height
    # still touch it; the rest of the ballistic phase is flight
    p.stance = np.where(p.flight > PressureSynthConfig().contact_height_m, FLIGHT, BOTH)
    p.rotate("left_shoulder", rx(-0.8 * kappa / k_max))
    p.rotate("right_shoulder", rx(-0.8 * kappa / k_max))


def _arm_raise(p, rng, s):
    t = p.t
    period = (t[-1] - 0.5) / 2.0
    up = 0.5 * (1 - np.cos(2 * np.pi * np.clip(t - 0.3, 0, None) / period))
    up = np.where(t > 0.3 + 2 * period, 0.0, up) * min(s["amp"], 1.05)
    elev = -ARM_DOWN + (ARM_DOWN + 1.2) * up        # shoulder roll from relaxed to ~70 deg above horizontal
    collar = 0.25 * np.clip(elev, 0, None)
    p.rotate("left_collar", rz(collar))
    p.rotate("right_collar", rz(-collar))
    p.rotate("left_shoulder", rz(elev - collar))
    p.rotate("right_shoulder", rz(-(elev - collar)))
    p.rotate("left_elbow", ry(-0.1 * np.ones_like(t)))
    p.rotate("right_elbow", ry(0.1 * np.ones_like(t)))
    _sway(p, rng, amp=0.008)


_BUILDERS = {"stand": _stand, "weight_shift": _weight_shift, "squat": _squat,
             "walk_in_place": _walk_in_place, "step_forward": _step_forward, "step_turn": _step_turn,
             "single_leg_balance": _single_leg_balance, "hop": _hop, "arm_raise": _arm_raise}


# ----------------------------------------------------------------------------------- grounding

def _contact_centroid(soles):
    """(T, 2, 3) per-foot centroid weighted towards its lowest points (weights exp(-dz / 1 cm))."""
    z = soles[..., 2]
    w = np.exp(-(z - z.min(axis=-1, keepdims=True)) / 0.01)
    return np.einsum("tfp,tfpk->tfk", w, soles) / w.sum(-1)[..., None]


def ground_translation(soles0, stance, flight):
    """Root translation (T, 3) for a body posed at transl = 0 with sole points ``soles0`` (T, 2, P, 3):
    lowest sole point on z = 0 (plus ``flight`` height), supporting foot fixed in the floor plane."""
    T = soles0.shape[0]
    z = -soles0[..., 2].min(axis=(1, 2)) + flight
    c = _contact_centroid(soles0)[..., :2]                      # (T, 2, 2)
    anchor = np.where(stance == RIGHT, 1, 0)
    idx = np.arange(1, T)
    d = np.zeros((T, 2))
    step = c[idx, anchor[idx]] - c[idx - 1, anchor[idx]]
    d[1:] = np.where((stance[1:] == FLIGHT)[:, None], 0.0, -step)
    xy = np.cumsum(d, axis=0)
    return np.concatenate([xy, z[:, None]], axis=1)


def simple_motion(name: str, fps: float = 30.0, num_frames: int | None = None, height: float = 1.70,
                  seed: int = 0, amplitude: float = 1.0) -> HumanMotion:
    """One of ``MOTIONS`` as a ``HumanMotion`` (world z up, facing +x, centred at the origin)."""
    if name not in _BUILDERS:
        raise ValueError(f"unknown simple motion {name!r}; choose from {', '.join(MOTIONS)}")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"simple motion {name}: fps must be positive, got {fps!r}")
    T = int(num_frames) if num_frames is not None else int(round(DEFAULT_DURATION_S[name] * fps))
    if T < 2:
        raise ValueError(f"simple motion {name}: needs at least 2 frames, got {T}")
    if not 0.0 < amplitude <= 1.5:
        raise ValueError(f"simple motion {name}: amplitude must be in (0, 1.5], got {amplitude}")
    rng = np.random.default_rng(seed)
    style = {"amp": amplitude * rng.uniform(0.88, 1.12), "rate": rng.uniform(0.92, 1.08)}
    t = np.arange(T) / float(fps)
    prog = _Program(t)
    _BUILDERS[name](prog, rng, style)

    local = np.broadcast_to(np.eye(3), (T, NUM_JOINTS, 3, 3)).copy()
    for joint, R in prog.local.items():
        local[:, JOINT_INDEX[joint]] = R
    world_root = rz(prog.yaw) @ SMPL_TO_ZUP @ prog.root
    global_orient = rotations.mat_to_axis_angle(world_root)
    body_pose = rotations.mat_to_axis_angle(local[:, 1:])
    body = BodyModel.builtin(height)
    posed0 = body.forward(global_orient, body_pose, np.zeros((T, 3)))
    soles0 = feet.sole_points(posed0.joints, posed0.rotations, height)
    transl = ground_translation(soles0, prog.stance, prog.flight)
    centre = (soles0[..., :2].mean(axis=(1, 2)) + transl[:, :2]).mean(axis=0)
    transl[:, :2] -= centre
    joints = posed0.joints + transl[:, None, :]
    soles = soles0 + transl[:, None, None, :]

    loads = foot_loads(soles, center_of_mass(joints), PressureSynthConfig(), where=f"simple motion {name}")
    contact = np.zeros((T, NUM_JOINTS), dtype=bool)
    for k, js in enumerate((LEFT_FOOT_JOINTS, RIGHT_FOOT_JOINTS)):
        contact[:, list(js)] = loads.foot_contact[:, k:k + 1]
    offset = pressure.pressure_offset(loads.foot_load[:, 0], loads.foot_load[:, 1])
    meta = {"generator": "pmx.data.simple_motions", "motion": name, "seed": int(seed),
            "amplitude": float(style["amp"]), "rate": float(style["rate"]),
            "stance": prog.stance.tolist(), "flight_frames": int((prog.stance == FLIGHT).sum())}
    return HumanMotion(
        fps=float(fps), global_orient=global_orient, body_pose=body_pose, transl=transl,
        joints=joints, joint_rot=np.asarray(posed0.rotations), betas=np.zeros(10), height=float(height),
        contact=contact, foot_load=loads.foot_load, pressure_offset=np.asarray(offset),
        contact_source="geometry", source=f"simple:{name}", metadata=meta,
    ).validate()
