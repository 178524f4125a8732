# Robust blind student (docs/design.md §8.3): configs/student_rough.yaml plus what differs first on hardware:
# sensing-to-actuation latency drawn per episode (0-20 ms of observation delay and 0-20 ms of action delay, 5 ms
# physics steps; legged_lbc/mdp/latency.py) and the feet's and joints' contact physics drawn per episode from
# what rubber feet and series-elastic drives span (legged_lbc/mdp/randomization.py: foot contact softness,
# torsional and rolling friction with condim 6, joint damping and dry friction), on top of the teacher's
# randomization. The teacher labels the student's states from the same delayed observations plus its current
# privileged ones.
#   python scripts/train_student.py --config configs/student_robust.yaml
base: student_rough.yaml
env:
  latency:
    action_steps: [0, 4]
    observation_steps: [0, 4]
  randomization:
    foot_contact:
      condim: 6
      timeconst_s: [0.01, 0.02]
      solimp_width_m: [0.001, 0.004]
      torsional_friction_m: [0.002, 0.01]
      rolling_friction_m: [0.0001, 0.001]
    joint_damping: [0.0, 0.5]
    joint_frictionloss: [0.0, 0.5]
