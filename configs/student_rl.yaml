# The distilled student fine-tuned by RL with the teacher's critic (issue #24; docs/design.md §8). The actor is the
# student checkpoint's TCN + head with a Gaussian head (learned std); the critic is the teacher's, checked first
# (explained variance on the student's roll-ins) and warmed up critic-only until it predicts. The env is the
# student's training env (the teacher's rewards, curriculum and randomization); keys under `env:` override it.
#   python scripts/train_student_rl.py --student export/anymal_c/student.pt --teacher export/anymal_c/teacher_rough.pt \
#       --config configs/student_rl.yaml --time-limit-min 30
# Variants from the same DAgger checkpoint, at equal wall time:
#   (a) DAgger continued:   scripts/train_student.py --config configs/student_rough.yaml init_from=export/anymal_c/student.pt
#   (b) this file:          critic frozen, lam 0 (the one-step advantage r + gamma V*(s') - V*(s) of the student's action)
#   (c) algorithm.critic_mode=finetune algorithm.lam=0.95
teacher: export/anymal_c/teacher_rough.pt
student: export/anymal_c/student.pt
seed: 1
max_iterations: 300
num_steps_per_env: 24
save_interval: 25
algorithm:
  critic_mode: frozen         # frozen (b) | finetune (c)
  lam: 0.0                    # 0 (b) | 0.95 (c)
  gamma: 0.99
  init_std: 0.2               # the teacher's learned std is 0.15-0.34 per action
  learning_rate: 1.0e-4       # the actor's, adaptive (desired_kl)
  critic_learning_rate: 3.0e-4
  desired_kl: 0.01
  clip_param: 0.2
  entropy_coef: 0.0
  num_learning_epochs: 4
  num_mini_batches: 4         # of whole envs
  warmup_ev: 0.5              # critic-only iterations until the explained variance on a fresh roll-in reaches this
  warmup_max_iterations: 20
  warmup_lam: 0.95
  imitation_weight: 1.0       # w * |mu - a_teacher|^2, annealed linearly to 0
  imitation_anneal_iterations: 100
