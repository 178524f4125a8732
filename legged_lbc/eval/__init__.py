"""Evaluation: deterministic rollouts and their metrics, difficulty sweeps, the walking benchmark."""
