"""Learning: training configs, rsl_rl runners, policy models, checkpoints and their schema."""
