# The deployed student keeps learning in the target world with only what a robot has (issue #24;
# legged_lbc/learning/target_world.py): our model with a drive it was not trained on (the ANYdrive v3 LSTM fitted to
# real logs), rewards from the state estimate (base velocity and orientation with the sensor noise), joint torques
# and the actions; no terrain or contact-force terms; a critic on the student's own history (the actor's encoder, a
# fresh value head, warmed up first); no teacher; the budget in robot time (the sum over all simulated robots).
#   python scripts/train_student_rl.py --config configs/student_rl_target.yaml --student export/anymal_c/student.pt
teacher: export/anymal_c/teacher_rough.pt   # not used in the target world (no critic, no imitation)
student: export/anymal_c/student.pt
seed: 1
max_iterations: 300
num_steps_per_env: 24
save_interval: 25
env:
  actuator:
    type: reference_lstm
    path: ../shared/reference/actuators/anydrive_v3_lstm.pt
  rewards:
    weights:
      foot_clearance: 0.0     # needs the terrain scan
      body_collision: 0.0     # needs contact forces
target:
  enabled: true
  robot_time_s: 3600.0        # one robot hour (e.g. 256 envs x 24 steps x 0.02 s = 123 s per iteration: 30 iterations)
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
