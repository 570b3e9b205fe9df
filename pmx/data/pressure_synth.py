"""Synthetic pressure-mat frames from sole points: what a MotionPRO-style mat would have read.

Model (all quantities per frame, vectorised over frames; no loop over time):

1. **Loaded sole points.** Each sole point (heel, ball, toe, ... from ``pmx.body.feet``) bears load
   with the weight ``clip((h_c - z) / h_c, 0, 1)``: 1 on the floor (z <= 0), falling linearly to 0 at
   ``contact_height_m`` above it. A foot is in support when any of its points bears weight.
2. **Per-foot load split** (fractions of body weight, summing to 1 while any foot is down and to 0
   in flight, as a static load would): single support puts everything on the supporting foot;
   double support gives the right foot the share ``s`` of the whole-body centre of mass projected,
   in the floor plane, onto the segment from the left foot's centre of pressure to the right one's
   (clipped to [0, 1]); this is the lever rule of a body in static equilibrium on two supports. It
   is ``pmx.contact_rule.right_share_from_com`` / ``loads_from_contacts``, the same rule the
   robot-side motions use.
3. **Within a foot** the foot's load is divided over its loaded points in proportion to their
   contact weight times a regional share. With ``pmx.body.feet``'s five sole points the loaded
   points are the ten ``FOOTPRINT`` points interpolated from them (heel, lateral midfoot, metatarsal
   heads, toes; a flat foot carries ~40 % on the heel, ~10 % midfoot, ~40 % forefoot, ~10 % toes);
   other point sets are used as given with ``region_weights`` (uniform by default).
4. **Footprints.** Each loaded point spreads its force as an isotropic Gaussian of standard
   deviation ``footprint_sigma_m`` over the mat cells (integral normalised analytically, so force
   falling outside the mat is lost, as on a real mat). Force per cell / cell area = pressure.
5. **Sensor.** Pressure in kPa maps linearly to counts (``full_scale_kpa`` reads 255), with
   multiplicative noise (``noise_rel``) and additive noise (``noise_counts``, counts), rounded to
   integers (8-bit quantisation), a dead band (readings below ``threshold_counts`` are 0, as mat
   electronics do; it also makes flight frames read exactly zero) and saturation at 255.

The whole-body centre of mass comes from the 24 joints with Winter's segment mass fractions
(``pmx.body.mass.center_of_mass``).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from pmx.body.feet import SOLE_POINT_NAMES
from pmx.body.mass import center_of_mass
from pmx.body.smpl_tree import NUM_JOINTS
from pmx.data.human import MatGeometry
from pmx.contact_rule import loads_from_contacts, right_share_from_com

GRAVITY = 9.81
BMI_DEFAULT = 22.0  # kg / m^2, for a body mass from height when none is given
# The footprint: contact points interpolated from pmx.body.feet's five sole points (heel, ball, toe,
# inner, outer) so the mat shows a continuous sole (heel, lateral midfoot, metatarsal heads, toes),
# each with its share of a flat foot's load: heel ~40 %, midfoot ~10 %, forefoot ~40 %, toes ~10 %,
# the distribution plantar-pressure studies report for quiet stance.
FOOTPRINT: tuple[tuple[str, dict, float], ...] = (
    ("heel", {"heel": 1.0}, 0.40),
    ("midfoot_rear", {"heel": 2 / 3, "outer": 1 / 3}, 0.05),
    ("midfoot_front", {"heel": 1 / 3, "outer": 2 / 3}, 0.05),
    ("inner", {"inner": 1.0}, 0.09),
    ("outer", {"outer": 1.0}, 0.09),
    ("ball", {"ball": 1.0}, 0.12),
    ("inner_ball", {"inner": 0.5, "ball": 0.5}, 0.05),
    ("outer_ball", {"outer": 0.5, "ball": 0.5}, 0.05),
    ("toe_base", {"ball": 0.5, "toe": 0.5}, 0.04),
    ("toe", {"toe": 1.0}, 0.06),
)


def footprint_matrix() -> tuple[np.ndarray, np.ndarray]:
    """(Q, 5) interpolation of the footprint points from the sole points, and their (Q,) load shares."""
    M = np.zeros((len(FOOTPRINT), len(SOLE_POINT_NAMES)))
    for q, (_, combo, _) in enumerate(FOOTPRINT):
        for name, c in combo.items():
            M[q, SOLE_POINT_NAMES.index(name)] = c
    return M, np.array([w for _, _, w in FOOTPRINT])

@dataclasses.dataclass(frozen=True)
class PressureSynthConfig:
    """Parameters of the synthetic mat (units in the names)."""

    contact_height_m: float = 0.02     # sole points bear load below this height (linear ramp)
    footprint_sigma_m: float = 0.02    # Gaussian footprint of one sole point
    full_scale_kpa: float = 100.0      # pressure read as 255 counts
    noise_rel: float = 0.05            # multiplicative sensor noise (std, fraction of the reading)
    noise_counts: float = 0.5          # additive sensor noise (std, counts)
    threshold_counts: int = 3          # dead band: readings below this are 0
    mass_kg: float | None = None       # body mass; None: BMI 22 at the motion's height
    region_weights: tuple[float, ...] | None = None   # per sole point, used as given; None with
    #                                                   pmx.body.feet's 5 points: the FOOTPRINT table

    def body_mass(self, height: float) -> float:
        return float(self.mass_kg) if self.mass_kg is not None else BMI_DEFAULT * float(height) ** 2


class FootLoads(NamedTuple):
    points: np.ndarray       # (T, 2, Q, 3) loaded points (footprint points or the given sole points)
    point_load: np.ndarray   # (T, 2, P) fraction of body weight carried by each sole point
    foot_load: np.ndarray    # (T, 2) [left, right] fractions of body weight (sum 1, or 0 in flight)
    foot_contact: np.ndarray  # (T, 2) bool, foot in support
    right_share: np.ndarray  # (T,) CoM lever-rule share of the right foot (used in double support)


class PressureSynthesis(NamedTuple):
    counts: np.ndarray       # (T, rows, cols) uint8
    loads: FootLoads
    com: np.ndarray          # (T, 3) whole-body centre of mass, world, m
    mass_kg: float


def _check_soles(sole_points, where: str) -> np.ndarray:
    s = np.asarray(sole_points, dtype=np.float64)
    if s.ndim != 4 or s.shape[1:2] != (2,) or s.shape[-1] != 3 or s.shape[2] < 1:
        raise ValueError(f"{where}: sole points have shape {s.shape}; expected (T, 2, P, 3) [left, right]")
    if not np.all(np.isfinite(s)):
        raise ValueError(f"{where}: sole points contain NaN or inf")
    return s


def foot_loads(sole_points, com, cfg: PressureSynthConfig = PressureSynthConfig(),
               where: str = "pressure synthesis") -> FootLoads:
    """Per-point and per-foot loads (fractions of body weight) from sole points and the CoM.

    ``sole_points`` (T, 2, P, 3) world (z up, floor z = 0); ``com`` (T, 3) or (T, 2) world.
    """
    s = _check_soles(sole_points, where)
    c = np.asarray(com, dtype=np.float64)
    if c.shape[0] != s.shape[0] or c.shape[-1] not in (2, 3) or c.ndim != 2:
        raise ValueError(f"{where}: CoM has shape {c.shape}; expected ({s.shape[0]}, 3)")
    if cfg.contact_height_m <= 0:
        raise ValueError(f"{where}: contact_height_m must be positive, got {cfg.contact_height_m}")
    P = s.shape[2]
    if cfg.region_weights is not None:
        region = np.asarray(cfg.region_weights, dtype=np.float64)
    elif P == len(SOLE_POINT_NAMES):
        M, region = footprint_matrix()
        s = np.einsum("qp,tfpk->tfqk", M, s)
        P = s.shape[2]
    else:
        region = np.ones(P)
    if region.shape != (P,) or np.any(region <= 0):
        raise ValueError(f"{where}: region_weights must be {P} positive numbers, got {cfg.region_weights}")
    ramp = np.clip((cfg.contact_height_m - s[..., 2]) / cfg.contact_height_m, 0.0, 1.0)  # (T, 2, P)
    w = ramp * region
    wsum = w.sum(axis=-1)                                                               # (T, 2)
    contact = wsum > 0
    # Centre of pressure of each foot's loaded points (the plain centroid where a foot is up).
    cop = np.where(contact[..., None],
                   np.einsum("tfp,tfpk->tfk", ramp, s) / np.maximum(ramp.sum(-1), 1e-12)[..., None],
                   s.mean(axis=2))
    share = right_share_from_com(c[:, :2], cop[:, :, None, :], clip=(0.0, 1.0))
    phi_l, phi_r = loads_from_contacts(contact, share)
    foot = np.stack([phi_l, phi_r], axis=-1)
    point = foot[..., None] * w / np.maximum(wsum, 1e-12)[..., None]
    return FootLoads(s, point, foot, contact, share)


def cell_centres(mat: MatGeometry) -> tuple[np.ndarray, np.ndarray]:
    """World x of each row's centre (rows,) and world y of each column's centre (cols,), m."""
    x = mat.origin_x + (np.arange(mat.rows) + 0.5) * mat.cell_m
    y = mat.origin_y + (np.arange(mat.cols) + 0.5) * mat.cell_m
    return x, y


def load_to_kpa(sole_points, point_load, mat: MatGeometry, body_weight_n: float,
                sigma_m: float) -> np.ndarray:
    """Noise-free pressure (T, rows, cols) in kPa of point loads (T, 2, P) (fractions of body weight)."""
    s = np.asarray(sole_points, dtype=np.float64)
    if sigma_m <= 0:
        raise ValueError(f"footprint sigma must be positive, got {sigma_m}")
    xr, yc = cell_centres(mat)
    T = s.shape[0]
    px = s[..., 0].reshape(T, -1)                      # (T, 2P)
    py = s[..., 1].reshape(T, -1)
    load = np.asarray(point_load, dtype=np.float64).reshape(T, -1) * body_weight_n   # N
    # Separable Gaussian: each factor integrates (over one axis) to one cell's share of the point's force.
    norm = mat.cell_m / (np.sqrt(2.0 * np.pi) * sigma_m)
    gx = norm * np.exp(-0.5 * ((xr[None, None, :] - px[..., None]) / sigma_m) ** 2)   # (T, 2P, rows)
    gy = norm * np.exp(-0.5 * ((yc[None, None, :] - py[..., None]) / sigma_m) ** 2)   # (T, 2P, cols)
    force = np.matmul((load[..., None] * gx).transpose(0, 2, 1), gy)                   # (T, rows, cols) N
    return force / (mat.cell_m ** 2) / 1000.0


def sensor_counts(kpa, cfg: PressureSynthConfig, rng: np.random.Generator) -> np.ndarray:
    """kPa (T, rows, cols) -> uint8 counts: gain, noise, rounding, dead band, saturation."""
    ideal = np.asarray(kpa, dtype=np.float64) * (255.0 / cfg.full_scale_kpa)
    noisy = ideal * (1.0 + cfg.noise_rel * rng.standard_normal(ideal.shape)) \
        + cfg.noise_counts * rng.standard_normal(ideal.shape)
    q = np.rint(noisy)
    q = np.where(q < cfg.threshold_counts, 0.0, q)
    return np.clip(q, 0, 255).astype(np.uint8)


def synthesize_pressure(sole_points, joints, mat: MatGeometry = MatGeometry(), height: float = 1.70,
                        cfg: PressureSynthConfig = PressureSynthConfig(), seed: int = 0,
                        where: str = "pressure synthesis") -> PressureSynthesis:
    """Mat counts (T, rows, cols) uint8 for a motion given its sole points (T, 2, P, 3) and joints."""
    s = _check_soles(sole_points, where)
    j = np.asarray(joints, dtype=np.float64)
    if j.shape != (s.shape[0], NUM_JOINTS, 3):
        raise ValueError(f"{where}: joints have shape {j.shape}; expected ({s.shape[0]}, 24, 3) "
                         f"to match {s.shape[0]} frames of sole points")
    com = center_of_mass(j)
    loads = foot_loads(s, com, cfg, where)
    mass = cfg.body_mass(height)
    kpa = load_to_kpa(loads.points, loads.point_load, mat, mass * GRAVITY, cfg.footprint_sigma_m)
    counts = sensor_counts(kpa, cfg, np.random.default_rng(seed))
    return PressureSynthesis(counts, loads, com, mass)
