# Flat-ground teacher: PPO (rsl_rl) on the motion-primitive action space (FTG + foot residuals + IK).
seed: 1
max_iterations: 1000
ppo:
  num_mini_batches: 2
model:
  init_std: 0.3
env:
  robot: anymal_c
  num_envs: 256             # per process: under torchrun the total is the world size x this (README "Distributed training")
  episode_length_s: 20.0
  decimation: 4
  # Ideal PD joints: this config bootstraps a gait from scratch. Through the SEA-fitted actuator net from scratch
  # the teacher did not learn to track (lin err 0.60 m/s after 1000 iterations, vs 0.15 reached at iteration 839
  # with PD; `benchmark.py walk`). configs/teacher_rough.yaml fine-tunes through the net (docs/design.md §6).
  actuator: {type: pd}
  # The pipeline's PD bootstrap runs this on elliptic cones (legged_lbc/pipeline.py PD_BOOTSTRAP_CONTACTS).
  commands:
    lin_vel_x: [-1.0, 1.0]
    lin_vel_y: [-0.5, 0.5]
    ang_vel_z: [-1.0, 1.0]
    zero_prob: 0.1
  actions:
    type: ftg
    ftg:
      initial_phase: trot        # Lee et al.: random; a trot start saves PPO from first learning to synchronise legs (docs/design.md §3)
      stride_from_command: true  # command-following stride prior (legged_lbc/mdp/ftg.py:stride_offset; docs/design.md §3)
  rewards:
    tracking_sigma: 0.25
    weights:
      lin_vel_tracking: 1.0
      ang_vel_tracking: 0.5
      lin_vel_z: -2.0
      ang_vel_xy: -0.05
      orientation: -1.0
      torques: -1.0e-5
      action_rate: -0.01
      action_smoothness: -0.005
      body_collision: -1.0
      stand_still: -0.5
      termination: -50.0
