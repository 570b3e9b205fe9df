"""The control rate of every policy pmx trains, exports and evaluates, written once.

50 Hz is BeyondMimic's and mjlab's policy rate (and Unitree's deployment controllers'): motions are
resampled to ``CONTROL_FPS`` (``pmx.resample``), the environment steps every ``CTRL_DT``
(``pmx.sim.config.EnvConfig.ctrl_dt``), retargeting writes motions at this rate. This module imports
nothing, so every package can import it.
"""

CONTROL_FPS: float = 50.0          # frames (policy steps) per second
CTRL_DT: float = 1.0 / CONTROL_FPS  # 0.02 s per policy step
