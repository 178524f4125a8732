# Robust rough-terrain teacher: configs/teacher_rough.yaml plus what differs first on hardware (the same additions
# as configs/student_robust.yaml, so the student's labels come from a teacher that acts well under them):
# sensing-to-actuation latency drawn per episode (0-20 ms of observation and 0-20 ms of action delay, 5 ms physics
# steps; legged_lbc/mdp/latency.py), and the feet's and joints' contact physics drawn per episode from what rubber
# feet and series-elastic drives span (legged_lbc/mdp/randomization.py). Fine-tune the rough teacher with it:
#   python scripts/train_teacher.py --config configs/teacher_robust.yaml --init-from export/anymal_c/teacher_rough.pt
base: teacher_rough.yaml
max_iterations: 300
env:
  randomization:
    foot_contact:
      condim: 6
      timeconst_s: [0.01, 0.02]
      solimp_width_m: [0.001, 0.004]
      torsional_friction_m: [0.002, 0.01]
      rolling_friction_m: [0.0001, 0.001]
    joint_damping: [0.0, 0.5]
    joint_frictionloss: [0.0, 0.5]
  latency:
    action_steps: [0, 4]
    observation_steps: [0, 4]
