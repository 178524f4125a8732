# Particle-filter terrain curriculum (Lee et al. 2020; docs/design.md §4.3), one filter per terrain type.
n_particle: 10          # particles per terrain type
n_traj: 6               # trajectories per particle needed before an update
n_evaluate: 10          # policy iterations between updates
p_replay: 0.05          # chance a particle is replaced by a draw from the replay memory
p_transition: 0.8       # else chance it moves to an adjacent grid value
band: [0.5, 0.9]        # desirable traversability band
init: easy              # easy: particles start at the easy end of each grid (+ init_spread cells); uniform
init_spread: 1          # grid cells above the easy end used at init
replay_size: 1000       # replay memory capacity (FIFO)
max_wait: 50            # iterations an update may wait for n_traj trajectories per particle
velocity_threshold: 0.2 # m/s, for the caller's traversability (command-projected base velocity)
velocity_window_s: 1.0  # s, the base velocity is averaged over this window (and the first window of an episode skipped; docs/design.md §4.2)
directional_velocity_threshold: null  # m/s, the threshold on directional types (stairs); null: velocity_threshold
speed_fraction: 0.5     # each threshold is capped at this fraction of the commanded speed (the evaluation's success asks for one half)
