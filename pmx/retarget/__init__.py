"""Retargeting human motion to the Unitree G1 with placo (``python -m pmx.retarget``).

``retarget(human, cfg) -> (Motion, report)``; see ``pmx.retarget.pipeline`` for the steps and
docs/retarget.md for the command line, defaults and measured figures.
"""

from pmx.retarget.config import RetargetConfig, TaskSpec, default_config
from pmx.retarget.pipeline import retarget

__all__ = ["RetargetConfig", "TaskSpec", "default_config", "retarget"]
