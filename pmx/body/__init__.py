"""Human body model: SMPL's 24-joint tree, a built-in anthropometric skeleton, forward kinematics."""
