# The robust student past imitation (issues #23/#24; docs/design.md §8.3): the robust DAgger student fine-tuned by
# RL with the teacher's critic fine-tuned (variant (c)), under latency and contact/joint physics drawn per episode
# with the joint damping and torsional foot friction widened to what a stiff drive and a worn, flattened rubber
# foot can reach (damping up to 1 N m s/rad, torsional friction up to 0.02 m): DAgger cannot take the student past
# its teacher's behaviour there, RL on the task can.
#   python scripts/train_student_rl.py --config configs/student_rl_robust.yaml --time-limit-min 45
base: student_rl.yaml
student: export/anymal_c/baselines/student_robust_ft250.pt
algorithm:
  critic_mode: finetune
  lam: 0.95
env:
  randomization:
    foot_contact:
      torsional_friction_m: [0.002, 0.02]
    joint_damping: [0.0, 1.0]
