# Blind student distilled on-policy (DAgger) from the shipped rough teacher (docs/design.md §8): a causal TCN over
# the last 2 s of proprioception (100 past policy steps at 50 Hz) and the teacher's action head. The env is the
# teacher's training env (terrain curriculum, domain randomization, actuator net), read from the teacher
# checkpoint; keys under `env:` here override it. Under torchrun env.num_envs (the teacher's 256 unless set) is per process.
#   python scripts/train_student.py --teacher export/anymal_c/teacher_rough.pt --config configs/student_rough.yaml
teacher: export/anymal_c/teacher_rough.pt
seed: 1
max_iterations: 601       # iterations 0..600: the shipped student (model_600.pt), 1976 s on a 2-core Intel Xeon
num_steps_per_env: 24
save_interval: 25
model:
  encoder: tcn          # tcn | mlp (an MLP over the flattened window)
  history: 100          # 0 = TCN-1 (no history), 20 = TCN-20
  channels: 34          # Lee et al. 2020's TCN-100 width
  kernel_size: 5
  train_head: true      # the head starts as the teacher's and is fine-tuned
algorithm:
  mode: dagger          # dagger: the student acts; bc: the teacher acts (behaviour cloning baseline)
  beta: 0.0             # DAgger's initial share of teacher actions
  action_loss_weight: 1.0
  latent_loss_weight: 1.0   # Lee et al. 2020 Eq. 1: equal weights
  learning_rate: 5.0e-4
  num_learning_epochs: 4
  num_mini_batches: 4
