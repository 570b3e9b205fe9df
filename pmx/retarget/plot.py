"""``--plot``: per-foot sole height and contact labels over time (human vs robot), and the pressure offset.

Three panels (matplotlib, Agg backend, PNG):

1. / 2. left / right foot: the robot's lowest sole point (mm above z = 0, MuJoCo FK of the motion),
   the human's contact modes as coloured bands (flat / heel off / toes up, from the human's ankle and
   toe-base labels), the robot's carried ``foot_contact`` as a step line, and the frames on which the
   robot's sole actually touches the floor (lowest point within ``quality.TOUCH_M``);
3. the pressure offset o_ref: the human's (source) and the one stored in the motion.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pmx.motion import build, kinematics
from pmx.retarget import ground, quality
from pmx.retarget.video import _aligned_human, human_modes

MODE_COLOURS = {ground.FLAT: "#9ecae1", ground.TOE: "#fdae6b", ground.HEEL: "#a1d99b"}


def plot_retarget(human, motion, path) -> Path:
    """Write the PNG figure of ``human`` (the retargeted ``HumanMotion``) and its G1 ``motion``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"{path}: the plot is written as .png")
    if not path.parent.exists():
        raise ValueError(f"{path}: folder {path.parent} does not exist")
    human = _aligned_human(human, motion)
    T, fps = motion.num_frames, float(motion.fps)
    t = np.arange(T) / fps
    bottom = 1000 * kinematics.sole_bottom_height(build.motion_kinematics(motion).sole_pos_w)   # mm
    fc = np.asarray(motion.foot_contact, bool)
    modes = human_modes(human, motion)
    fig, axes = plt.subplots(3, 1, figsize=(11, 7), sharex=True)
    top = max(30.0, float(np.percentile(bottom, 98)))
    for f, (ax, side) in enumerate(zip(axes[:2], ("left", "right"))):
        for mode, colour in MODE_COLOURS.items():
            ax.fill_between(t, 0, top, where=modes[:, f] == mode, step="mid", color=colour, alpha=0.6,
                            lw=0, label=f"human {ground.MODE_NAMES[mode]}")
        ax.plot(t, bottom[:, f], color="k", lw=1.0, label="robot lowest sole point")
        ax.step(t, np.where(fc[:, f], -0.1 * top, np.nan), where="mid", color="tab:red", lw=3,
                label="robot foot_contact")
        touch = bottom[:, f] <= 1000 * quality.TOUCH_M
        ax.step(t, np.where(touch, -0.2 * top, np.nan), where="mid", color="tab:purple", lw=3,
                label=f"robot sole on floor (<= {1000 * quality.TOUCH_M:g} mm)")
        ax.set_ylim(-0.3 * top, top)
        ax.set_ylabel(f"{side} sole height (mm)")
        ax.legend(loc="upper right", fontsize=7, ncol=3)
    ax = axes[2]
    if human.pressure_offset is not None:
        ax.plot(t, human.pressure_offset, color="tab:blue", lw=2, alpha=0.6, label=f"human ({human.contact_source})")
    if motion.pressure_offset is not None:
        ax.plot(t, motion.pressure_offset, color="k", lw=1, ls="--", label="G1 motion")
    ax.set_ylim(-0.1, 2.1)
    ax.set_yticks([0, 0.5, 1, 2])
    ax.set_ylabel("pressure offset o_ref")
    ax.set_xlabel("time (s)")
    ax.legend(loc="upper right", fontsize=7)
    fig.suptitle(f"{human.source}: retarget contacts and pressure ({T} frames at {fps:g} fps)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
