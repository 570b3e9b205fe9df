"""Configuration of the G1 tracking task: one frozen dataclass per concern, defaults = BeyondMimic.

Variants are functions returning ``dataclasses.replace(default(), ...)``; configs are static (never
traced). Reward weights and stds live here only; the term functions read them by name.
"""

from __future__ import annotations

import dataclasses
from dataclasses import field
from typing import Literal, get_args

from pmx.control_rate import CTRL_DT
from pmx.g1.scene import SceneConfig


@dataclasses.dataclass(frozen=True)
class PressureRewardConfig:
    """PSP's pressure-offset reward term ``foot_pressure_offset``, r_p = exp(-(o_R - o_ref)^2 / std^2),
    at weight w: the values ``psp()`` sets (``python -m pmx.train_policy --pressure-weight/--pressure-std``)."""
    weight: float = 0.5
    std: float = 0.4


@dataclasses.dataclass(frozen=True)
class RewardConfig:
    # name -> weight; costs return positive magnitudes and take negative weights. Weight 0 = off.
    weights: dict = field(default_factory=lambda: {
        "motion_global_anchor_pos": 0.5,
        "motion_global_anchor_ori": 0.5,
        "motion_body_pos": 1.0,
        "motion_body_ori": 1.0,
        "motion_body_lin_vel": 1.0,
        "motion_body_ang_vel": 1.0,
        "action_rate_l2": -0.1,
        "joint_limit": -10.0,
        "undesired_contacts": -0.1,
        "foot_pressure_offset": 0.0,    # PSP's r_p; 0 gives plain BeyondMimic
    })
    stds: dict = field(default_factory=lambda: {
        "motion_global_anchor_pos": 0.3,
        "motion_global_anchor_ori": 0.4,
        "motion_body_pos": 0.3,
        "motion_body_ori": 0.4,
        "motion_body_lin_vel": 1.0,
        "motion_body_ang_vel": 3.14,
        "foot_pressure_offset": PressureRewardConfig.std,
    })
    scale_by_dt: bool = True             # IsaacLab / mjlab multiply every term by the control dt
    soft_joint_limit_factor: float = 0.9  # joint_limit penalises leaving 90 % of the range
    undesired_contact_force: float = 1.0  # N


@dataclasses.dataclass(frozen=True)
class AdaptiveTrackingConfig:
    """PBHC's adaptive motion tracking (docs/pbhc.md): the tracking factor sigma of each exponential
    tracking term ``exp(-err / sigma)`` (sigma = std**2 of ``RewardConfig.stds``, its initial value)
    follows sigma <- min(sigma, ema(err)) with ema <- (1 - alpha) ema + alpha mean_envs(err) every
    control step, starting from ema = sigma. ``floor_fraction`` bounds sigma below by that fraction
    of its initial value (pmx's addition; the paper gives no floor). ``terms`` lists the adapted
    terms (empty: every active term that has an error function, ``rewards.TRACKING_ERRORS``)."""
    enabled: bool = False
    alpha: float = 1e-3   # EMA rate of the adaptive tracking factors (python -m pmx.train_policy --tracking-alpha)
    floor_fraction: float = 0.01
    terms: tuple = ()


@dataclasses.dataclass(frozen=True)
class NoiseConfig:
    """Uniform observation noise half-widths (BeyondMimic)."""
    enabled: bool = True
    motion_anchor_pos_b: float = 0.25
    motion_anchor_ori_b: float = 0.05
    base_lin_vel: float = 0.5
    base_ang_vel: float = 0.2
    joint_pos_rel: float = 0.01
    joint_vel_rel: float = 0.5


# PBHC's actor observation (KungfuBot's released ``obs/motion_tracking/main.yaml``, docs/pbhc.md): the
# terms of one frame, pmx's name -> PBHC's. PBHC concatenates an observation's terms in the sorted
# order of its names, the history block (``history_actor``) among them.
PBHC_OBS_NAMES = {"actions": "actions", "base_ang_vel": "base_ang_vel", "joint_pos_rel": "dof_pos",
                  "joint_vel_rel": "dof_vel", "projected_gravity": "projected_gravity",
                  "motion_phase": "ref_motion_phase"}
PBHC_HISTORY_NAME = "history_actor"


@dataclasses.dataclass(frozen=True)
class ProprioObsConfig:
    """PBHC's actor observation: proprioception with a history and the motion phase, no reference
    targets (docs/pbhc.md). Disabled (the default): BeyondMimic's actor (``observations.policy_terms``).

    One frame is ``terms``, each term (value + U(-noise, noise)) * scale (PBHC adds its noise before
    scaling; widths in the term's own units, off with ``NoiseConfig.enabled``); the actor sees the
    current frame and the ``history`` frames before it (explicit env state, zeros after a reset), in
    PBHC's order (``observations.proprio_order``). A motion library adds the world's clip as a
    one-hot after them (``clip_one_hot``)."""
    enabled: bool = False
    history: int = 4
    terms: tuple = ("actions", "base_ang_vel", "joint_pos_rel", "joint_vel_rel", "projected_gravity",
                    "motion_phase")
    scales: dict = field(default_factory=lambda: {"base_ang_vel": 0.25, "joint_vel_rel": 0.05})   # others 1
    noise: dict = field(default_factory=lambda: {"base_ang_vel": 0.3, "projected_gravity": 0.2,
                                                 "joint_pos_rel": 0.01, "joint_vel_rel": 1.0})
    clip_one_hot: bool = True   # motion library: the clip as a one-hot (a single motion: never)


@dataclasses.dataclass(frozen=True)
class ResetConfig:
    """Reference-state initialisation noise (uniform half-widths)."""
    pos_xy: float = 0.05
    pos_z: float = 0.01
    roll_pitch: float = 0.1
    yaw: float = 0.2
    lin_vel_xy: float = 0.5
    lin_vel_z: float = 0.2
    ang_vel_roll_pitch: float = 0.52
    ang_vel_yaw: float = 0.78
    joint_pos: float = 0.1


@dataclasses.dataclass(frozen=True)
class RandomizationConfig:
    enabled: bool = True
    # BeyondMimic draws 0.3-1.6. In MJX (float32 Newton, 3/5 iterations) pyramidal point contacts
    # below ~0.5 make standing feet chatter (CPU MuJoCo is fine); 0.6 keeps a margin. For the full
    # range use SceneConfig(iterations=6, ls_iterations=10) (measured stable at 0.3; speed not measured).
    friction: tuple = (0.6, 1.6)
    joint_default_offset: float = 0.01
    torso_com_offset: tuple = (0.025, 0.05, 0.05)   # x, y, z half-widths
    push_interval_s: tuple = (1.0, 3.0)
    push_lin_vel: tuple = (0.5, 0.5, 0.2)
    push_ang_vel: tuple = (0.52, 0.52, 0.78)
    # PBHC's (None / (0, 0): off): every link's mass and inertia times one U(lo, hi) draw per link and
    # world; each joint's Kp and Kd times their own U(lo, hi); the applied action that of 0..n steps
    # before, n drawn per episode (pmx.sim.randomize)
    link_mass_scale: tuple | None = None
    pd_gain_scale: tuple | None = None
    action_delay_steps: tuple = (0, 0)


BEYONDMIMIC_FALLS = ("anchor_height", "anchor_orientation", "end_effector_height")


@dataclasses.dataclass(frozen=True)
class TerminationConfig:
    """The falls (``terms``, ``pmx.sim.terminations.FALL_FNS``) and their thresholds. BeyondMimic's
    three by default; PBHC's ``gravity`` (the robot's projected gravity tilted: ||g_xy|| > gravity_xy)
    and ``motion_far`` (any body farther than a threshold from its reference position: motion_far,
    moved by the length curriculum during training, ``LengthCurriculumConfig``; motion_far_eval in
    PBHC's evaluation, ``pmx.eval``'s completion ratio)."""
    anchor_height: float = 0.25          # |z_ref - z_robot| of the anchor body
    anchor_gravity_z: float = 0.8        # |g_z(ref) - g_z(robot)| of the projected gravity
    end_effector_height: float = 0.25    # any end effector |z_ref - z_robot|
    episode_length_s: float = 10.0
    terms: tuple = BEYONDMIMIC_FALLS
    gravity_xy: float = 0.75             # PBHC: ||(g_x, g_y)|| of the gravity in the pelvis frame
    motion_far: float = 1.5              # PBHC: m, any body's |p_ref - p_robot| (the curriculum's start)
    motion_far_eval: float = 0.7         # PBHC's evaluation (ratio_eps.py): the threshold held fixed


@dataclasses.dataclass(frozen=True)
class LengthCurriculumConfig:
    """PBHC's curricula on the running mean episode length L (HumanoidVerse's episode manager): at
    every control step in which episodes end (n of them, mean length l), L <- L (1 - n / average_over)
    + l n / average_over, from L = 0; then the motion_far threshold is multiplied by
    (1 + motion_far_degree) when L < level_down and by (1 - motion_far_degree) when L > level_up,
    clipped to motion_far_range, and the penalty scale (it multiplies the ``penalty_terms``, from
    penalty_start) by (1 - penalty_degree) when L < level_down and (1 + penalty_degree) when
    L > level_up, clipped to penalty_range (``pmx.rl.length_curriculum``)."""
    enabled: bool = False
    average_over: float = 10000.0        # HumanoidVerse's num_compute_average_epl
    level_down: float = 40.0             # control steps
    level_up: float = 42.0
    motion_far_degree: float = 2.5e-5
    motion_far_range: tuple = (0.3, 2.0)
    penalty_start: float = 0.1
    penalty_degree: float = 1e-5
    penalty_range: tuple = (0.0, 1.0)
    penalty_terms: tuple = ("action_rate_l2", "joint_limit", "undesired_contacts")


@dataclasses.dataclass(frozen=True)
class SamplingConfig:
    """BeyondMimic's adaptive start sampling over bins of about bin_seconds (pmx.sim.commands), per
    clip of a motion library; the clip itself is drawn with probability proportional to its
    duration times (clip_uniform + its failure rate), the rate an EMA over iterations at
    clip_ema_alpha (docs/environment.md, "Motion libraries")."""
    enabled: bool = True
    bin_seconds: float = 1.0
    ema_alpha: float = 0.001
    uniform_ratio: float = 0.1
    kernel_size: int = 1
    kernel_lambda: float = 0.8
    clip_uniform: float = 0.1     # a clip's weight: its duration x (this + its failure rate); large: by duration
    clip_ema_alpha: float = 0.1   # EMA rate per iteration of each clip's failure rate


@dataclasses.dataclass(frozen=True)
class PressureConfig:
    contact_force: float = 5.0   # N: a foot is in contact (and loads the offset) above this
    k: float = 2.0               # airborne value of the offset


# MJX's physics implementations (pmx.sim.physics): its JAX one, MJX-Warp (NVIDIA Warp kernels, the optional
# ``warp`` extra), or "auto": the faster of the two on the device by pmx's measurement (docs/environment.md)
Impl = Literal["auto", "jax", "warp"]
IMPL_CHOICES = get_args(Impl)
WARP_REQUIREMENT = "warp-lang==1.18.0"   # the Warp that mujoco-mjx[warp] 3.17.0 pins: pyproject's `warp` extra


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    ctrl_dt: float = CTRL_DT   # pmx.control_rate: 50 Hz
    scene: SceneConfig = SceneConfig()
    rewards: RewardConfig = RewardConfig()
    tracking: AdaptiveTrackingConfig = AdaptiveTrackingConfig()
    noise: NoiseConfig = NoiseConfig()
    reset: ResetConfig = ResetConfig()
    randomization: RandomizationConfig = RandomizationConfig()
    terminations: TerminationConfig = TerminationConfig()
    length_curriculum: LengthCurriculumConfig = LengthCurriculumConfig()   # PBHC's
    sampling: SamplingConfig = SamplingConfig()
    pressure: PressureConfig = PressureConfig()
    state_estimation: bool = True   # False drops anchor position and base linear velocity (policy)
    extra_critic_terms: tuple = ()  # observation terms appended to the critic's (PBHC's privileged inputs)
    critic_scales: dict = field(default_factory=dict)   # critic term -> scale (PBHC's obs_scales); others 1
    actor: ProprioObsConfig = ProprioObsConfig()   # PBHC's actor observation when enabled
    # PBHC's reward vectorisation (its ``use_vec_reward``): one value head per active reward term, GAE per
    # term, the advantages summed over the terms (pmx.rl.losses); False: one value head (Brax's loss)
    vector_reward: bool = False
    impl: Impl = "auto"   # MJX physics implementation (pmx.sim.physics; python -m pmx.train_policy --impl)

    def __post_init__(self):
        if self.impl not in IMPL_CHOICES:
            raise ValueError(f"EnvConfig.impl {self.impl!r}: expected one of {', '.join(IMPL_CHOICES)}")

    @property
    def n_substeps(self) -> int:
        n = round(self.ctrl_dt / self.scene.timestep)
        if abs(n * self.scene.timestep - self.ctrl_dt) > 1e-9:
            raise ValueError(f"ctrl_dt {self.ctrl_dt} is not a multiple of the physics dt {self.scene.timestep}")
        return n


def default() -> EnvConfig:
    return EnvConfig()


def to_record(cfg: EnvConfig) -> dict:
    """The config as plain JSON-able values (``dataclasses.asdict``): what a policy bundle records of
    its run (``policy.json["env_config"]``); ``from_record`` reads it back."""
    return dataclasses.asdict(cfg)


def from_record(record: dict, cls=EnvConfig):
    """The ``cls`` instance (default ``EnvConfig``) of a ``to_record`` dict, also after a JSON round
    trip (lists back to tuples where the field is a tuple). A field the record lacks (a
    record older than the field) takes its default; a key the config has no field for is an error."""
    if not isinstance(record, dict):
        raise ValueError(f"{cls.__name__}: expected a dict, got {type(record).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(record) - set(fields))
    if unknown:
        raise ValueError(f"{cls.__name__} has no field {', '.join(map(repr, unknown))}")
    values = {}
    for name, value in record.items():
        f = fields[name]
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        if dataclasses.is_dataclass(default):
            try:
                value = from_record(value, type(default))
            except ValueError as e:
                raise ValueError(f"{name}: {e}") from None
        elif isinstance(default, tuple) or (isinstance(value, list) and "tuple" in str(f.type)):
            value = tuple(value)   # (also a field whose default is None, e.g. ``tuple | None``)
        values[name] = value
    return cls(**values)


def beyondmimic() -> EnvConfig:
    """Plain BeyondMimic: pressure weight 0."""
    return default()


def psp(weight: float = PressureRewardConfig.weight, std: float = PressureRewardConfig.std) -> EnvConfig:
    """PSP: BeyondMimic plus the pressure-offset reward."""
    base = default()
    weights = dict(base.rewards.weights, foot_pressure_offset=weight)
    stds = dict(base.rewards.stds, foot_pressure_offset=std)
    return dataclasses.replace(base, rewards=dataclasses.replace(base.rewards, weights=weights, stds=stds))


# PBHC's initial tracking factors, converted to pmx's errors (docs/pbhc.md, "Reward terms"): PBHC
# averages squared position / velocity differences over x, y, z where pmx sums them, so its 0.015
# (body position), 0.01 (feet), 1.0 (body velocity) and 15.0 (angular velocity) become 3x here;
# rotation (squared angle) and joint errors (mean over joints) keep PBHC's values.
PBHC_SIGMA = {
    "motion_global_anchor_pos": 0.3 ** 2,     # BeyondMimic's std 0.3 (PBHC's body term is global)
    "motion_global_anchor_ori": 0.4 ** 2,
    "motion_body_pos": 3 * 0.015,
    "motion_body_ori": 0.1,
    "motion_body_lin_vel": 3 * 1.0,
    "motion_body_ang_vel": 3 * 15.0,
    "motion_feet_pos": 3 * 0.01,
    "motion_joint_pos": 0.3,
    "motion_joint_vel": 30.0,
}
PBHC_WEIGHTS = {
    "motion_global_anchor_pos": 0.5, "motion_global_anchor_ori": 0.5,   # BeyondMimic's (see PBHC_SIGMA)
    "motion_body_pos": 1.0, "motion_body_ori": 0.5, "motion_body_lin_vel": 0.5, "motion_body_ang_vel": 0.5,
    "motion_feet_pos": 1.5, "motion_joint_pos": 1.0, "motion_joint_vel": 1.0,
    "feet_contact_mask": 0.5,
    "action_rate_l2": -0.5, "joint_limit": -10.0, "undesired_contacts": -0.1,
    "termination": -200.0,   # paid on a terminating step (a fall), not on a time-out
    "foot_pressure_offset": 0.0,
}
# PBHC's critic beyond pmx's critic terms: the reference's body positions (local_ref_rigid_body_pos),
# projected gravity and the motion phase; the actor's history frames are appended too
PBHC_CRITIC_TERMS = ("ref_body_pos_b", "projected_gravity", "motion_phase")
PBHC_FALLS = ("gravity", "motion_far")   # PBHC's terminations (its motion_tracking termination config)
# PBHC's domain randomisation (its motion-tracking domain_rand config). Friction: PBHC draws 0.2-1.2;
# the lower bound stays at pmx's MJX floor (RandomizationConfig.friction: below ~0.5 standing feet
# chatter in MJX's float32 solver), the upper is PBHC's
PBHC_RANDOMIZATION = {
    "push_interval_s": (5.0, 10.0), "push_lin_vel": (0.1, 0.1, 0.0), "push_ang_vel": (0.0, 0.0, 0.0),
    "torso_com_offset": (0.05, 0.05, 0.01), "link_mass_scale": (0.9, 1.1), "pd_gain_scale": (0.9, 1.1),
    "friction": (0.6, 1.2), "action_delay_steps": (0, 2),
}


def pbhc() -> EnvConfig:
    """PBHC (KungfuBot) as its released configuration defines it (docs/pbhc.md): PBHC's actor
    observation (proprioception with a 4-step history and the motion phase, no reference targets),
    its terminations (gravity, motion_far) with the length curriculum of the motion_far threshold
    and of the penalties, its tracking terms, weights and termination penalty with adaptive tracking
    factors, a privileged critic with the reference's body positions (its terms scaled as the
    actor's, PBHC's one obs_scales: PBHC trains without an observation normaliser,
    ``pmx.rl.ppo_config.PBHC_PPO``), and one value head per reward term."""
    base = default()
    stds = dict(base.rewards.stds, **{k: v ** 0.5 for k, v in PBHC_SIGMA.items()})
    rewards = dataclasses.replace(base.rewards, weights=dict(PBHC_WEIGHTS), stds=stds)
    return dataclasses.replace(base, rewards=rewards, tracking=AdaptiveTrackingConfig(enabled=True),
                               extra_critic_terms=PBHC_CRITIC_TERMS, actor=ProprioObsConfig(enabled=True),
                               critic_scales=dict(ProprioObsConfig().scales), vector_reward=True,
                               terminations=dataclasses.replace(base.terminations, terms=PBHC_FALLS),
                               length_curriculum=LengthCurriculumConfig(enabled=True),
                               randomization=dataclasses.replace(base.randomization, **PBHC_RANDOMIZATION))


def without_reset_noise(cfg: EnvConfig) -> EnvConfig:
    """Worlds start exactly at the reference state (every ``ResetConfig`` half-width 0)."""
    return dataclasses.replace(cfg, reset=ResetConfig(**{f.name: 0.0 for f in dataclasses.fields(ResetConfig)}))


def deterministic(cfg: EnvConfig) -> EnvConfig:
    """No observation noise, reset noise, randomisation or pushes (tests, evaluation baselines)."""
    return dataclasses.replace(without_reset_noise(cfg), noise=dataclasses.replace(cfg.noise, enabled=False),
                               randomization=dataclasses.replace(cfg.randomization, enabled=False))
