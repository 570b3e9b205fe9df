"""Training-side pieces (PPO trainer, pressure curriculum)."""
