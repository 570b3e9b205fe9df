"""FRAPPE++ (PressMimic): RGB + pressure -> SMPL motion estimator in Flax. See docs/estimator.md."""
