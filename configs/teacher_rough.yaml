# Rough-terrain teacher: the flat teacher's PPO setup on heightfields with the particle-filter terrain curriculum
# (hills, steps, stairs; docs/design.md §4) and domain randomization (friction, mass/CoM, motor strength,
# encoder bias, pushes, observation noise; docs/design.md §5). Start from scratch or fine-tune a flat teacher:
#   python scripts/train_teacher.py --config configs/teacher_rough.yaml
seed: 1
max_iterations: 3000
save_interval: 25
# The run ends with the greedy soup of its own checkpoints every 100 iterations over the last 1000, scored on the
# acceptance rows (32 episodes, seed 7; legged_lbc/eval/run_soup.py): neighbouring checkpoints trade skills, and on
# three runs the soup was better than the last checkpoint on some row in two and not worse in any (docs/design.md §7).
soup_greedy: {enabled: true, window: 1000, every: 100}
ppo:
  num_mini_batches: 2
  desired_kl: 0.02       # fine-tuning (docs/design.md §7): at 0.01 the adaptive lr sat at 2e-5..5e-5 and tracking did not improve
  entropy_coef: 0.001    # at 0.005 the policy's std grew (0.27 -> 0.34 over 1000 iterations)
model:
  init_std: 0.3
env:
  robot: anymal_c
  num_envs: 256             # per process: under torchrun the total is the world size x this (README "Distributed training")
  episode_length_s: 10.0   # 20 s gave the particle filters one update per ~50 iterations (n_traj per particle)
  decimation: 4
  # Joints driven by the actuator network fitted to the SEA drive proxy (export/anymal_c/actuators/PROVENANCE.md;
  # docs/design.md §6), evaluated inside the physics step: the teacher the student imitates and the robot runs.
  # Start it from the flat (PD) teacher with --init-from. `env.actuator.type=pd` gives ideal PD joints.
  actuator: {type: net, path: export/anymal_c/actuators/sea_fit.pt}
  # env i gets type i % 8 (3/8 hills, 2/8 stairs up, 1/8 stairs down, 1/8 steps, 1/8 flat); parameters from that
  # type's particle filter. Flat keeps the omnidirectional gait (rough-only training rolled over on flat). Stairs
  # up and down have filters of their own: one filter over both directions averages an easy descent with a failed
  # climb into the desirable band, and climbing 0.12 m fell from 0.94 to 0 while its step height stayed ~0.14.
  # Two of the three hills filters keep the evaluated frequency 0.6: free, all three sat at 0.27-0.34 (the easy
  # end) while amplitude rose, and hills 1.0 at frequency 0.6 stayed at 0.75 (docs/design.md §4.3). The stairs-up
  # filters keep the evaluated 0.3 m tread: free, one narrowed its treads to 0.21 m while its risers stayed at
  # 0.05 m, and stairs 0.12 up ended at 12 % after 2 h (§4.3).
  terrain: curriculum:hills,stairs:direction=up,step_width=0.3,steps,hills:frequency=0.6,stairs:direction=down,flat,hills:frequency=0.6,stairs:direction=up,step_width=0.3
  terrain_edge_margin: 0.5
  # overrides of terrains/curriculum.yaml. On stairs a step counts as traversed at half the commanded speed (the
  # evaluation's success); with Lee et al.'s 0.2 m/s the filters kept 0.14 m risers that the robot climbed at 0.25 m/s
  # for a 0.6 m/s command, and stairs 0.12 up stayed at 0.84 (docs/design.md §4.2). Traversability is nearly
  # bimodal under the training randomization, so with the band [0.5, 0.9] the filters settled below the evaluated
  # difficulty; [0.4, 0.8] trains them harder and was ahead on hills 1.0 and stairs 0.12 up on two seeds (§7).
  curriculum: {directional_velocity_threshold: 1.0, band: [0.4, 0.8]}
  commands:
    lin_vel_x: [-1.0, 1.0]
    lin_vel_y: [-0.5, 0.5]
    ang_vel_z: [-1.0, 1.0]
    zero_prob: 0.1
    # half of the non-stairs commands steer ωz to a random heading (legged_gym): drift from a heading costs
    # tracking reward, which slow yaw drift under a drawn ωz barely does (a teacher trained without heading
    # commands turned ~60° in 10 s on hills with ωz = 0 commanded; docs/design.md §5.1)
    heading_prob: 0.5
  actions:
    type: ftg
    ftg:
      initial_phase: trot
      stride_from_command: true
      swing_height: 0.2      # Lee et al. 2020 (docs/design.md §3); 0.12 left the feet at 0.12 m risers (stairs up: stuck)
  # Falls are base contact or tilt (legged_gym's ANYmal setup); thigh and shank contacts are penalized
  # (body_collision), not terminal: knees touch stair edges and hill flanks while the robot walks on
  # (docs/design.md §5.4).
  terminations: {thigh_contact: false}
  randomization:
    friction: {enabled: true, mean: 0.7, std: 0.2, min: 0.1, per_foot: true}
    added_mass_kg: [-2.0, 5.0]
    com_offset_m: [-0.03, 0.03]
    motor_strength: [0.9, 1.1]
    joint_pos_offset_rad: 0.02
    push: {enabled: true, interval_s: [4.0, 10.0], duration_s: [0.2, 2.0], force_n: [20.0, 150.0]}
    observation_noise: {enabled: true}     # Lee et al.'s student noise amplitudes (legged_lbc/mdp/randomization.py; docs/design.md §5.5)
  # The rewards the shipped rough teacher's critic was last trained with (export/anymal_c/PROVENANCE.md: its
  # lineage ended on tracking_sigma 0.1 and termination -100), so a student's RL with that critic sees the
  # reward it predicts; sharper tracking also stops slow climbs from paying (docs/design.md §7).
  rewards:
    tracking_sigma: 0.1
    foot_clearance_height: 0.08
    weights:
      lin_vel_tracking: 1.0
      ang_vel_tracking: 0.5
      lin_vel_z: -1.0
      ang_vel_xy: -0.05
      orientation: -0.5
      torques: -1.0e-5
      action_rate: -0.01
      action_smoothness: -0.005
      foot_clearance: 0.2
      body_collision: -1.0
      stand_still: -0.5
      termination: -100.0
