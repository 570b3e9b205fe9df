"""pmx evaluation: ``pmx.eval.metrics`` is the one metrics module (imitation and motion-capture metrics)."""
