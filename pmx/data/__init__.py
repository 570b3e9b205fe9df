"""Human-side data: containers, MotionPRO / AMASS / BVH readers, contact labels, mat pressure, synthesis."""
