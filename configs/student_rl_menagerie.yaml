# The deployed student keeps learning in another MuJoCo model of the robot: MuJoCo Menagerie's ANYmal C (issue #24;
# legged_lbc/learning/mjcf_world.py), read from the shared reference folder, never copied into the repository. Its own
# bodies, masses, inertias, joint damping and frictionloss, soft condim-6 feet and 2 ms timestep; our actuator net on
# its joints (the student's drive); the student's terrain curriculum as heightfield tiles; the student's observation
# frame and randomization (pushes, payload, motor strength, encoder offsets, sensor noise). Rewards come from the
# state estimate (base velocity and orientation with the sensor noise), joint torques and the actions: no terrain or
# contact-force terms; a critic on the student's own history (the actor's encoder, a fresh value head, warmed up
# first); no teacher; the budget in robot time (the sum over all simulated robots).
#   python scripts/train_student_rl.py --config configs/student_rl_menagerie.yaml --student export/anymal_c/student.pt
teacher: export/anymal_c/teacher_rough.pt   # not used in the target world (no critic, no imitation)
student: export/anymal_c/student.pt
seed: 1
max_iterations: 300
num_steps_per_env: 24
save_interval: 25
env:
  actuator:                   # the student's training drive: the net fitted to the SEA proxy's logs
    type: net
    path: export/anymal_c/actuators/sea_fit.pt
  rewards:
    weights:
      foot_clearance: 0.0     # needs the terrain scan
      body_collision: 0.0     # needs contact forces
  randomization:
    friction:
      enabled: false          # Menagerie's own feet decide the contact (priority 1, friction 0.8)
target:
  enabled: true
  mjcf: ../shared/reference/menagerie_anymal_c/anymal_c.xml   # relative to the repository root, or absolute
  robot_time_s: 3600.0        # one robot hour (256 envs x 24 steps x 0.02 s = 123 s per iteration: 30 iterations)
algorithm:
  critic_mode: finetune       # the history critic starts untrained: it must learn
  lam: 0.95
  init_std: 0.2
  learning_rate: 1.0e-4
  critic_learning_rate: 1.0e-3
  warmup_ev: 0.5
  warmup_max_iterations: 10
  imitation_weight: 0.0       # no teacher
  anchor_weight: 1.0          # |mu - mu_0|^2 toward the start student's actions: without it the fine-tune on the
                              # ANYdrive LSTM unlearned stairs (randomized 0.95 -> 0.64; docs/design.md §8.2)
