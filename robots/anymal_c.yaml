# ANYmal C, from example-robot-data's anymal_c_simple_description (found in the installed package).
name: anymal_c
urdf: anymal_c_simple_description/urdf/anymal.urdf
# Canonical joint order used everywhere in legged_lbc: legs LF, RF, LH, RH; joints HAA, HFE, KFE.
joint_names: [LF_HAA, LF_HFE, LF_KFE, RF_HAA, RF_HFE, RF_KFE, LH_HAA, LH_HFE, LH_KFE, RH_HAA, RH_HFE, RH_KFE]
foot_frames: [LF_FOOT, RF_FOOT, LH_FOOT, RH_FOOT]
base_body: base
thigh_bodies: [LF_thigh_fixed, RF_thigh_fixed, LH_thigh_fixed, RH_thigh_fixed]
shank_bodies: [LF_shank_fixed, RF_shank_fixed, LH_shank_fixed, RH_shank_fixed]
# Default standing pose (rad), canonical order.
default_joint_pos: [0.0, 0.6, -0.9, 0.0, 0.6, -0.9, 0.0, -0.6, 0.9, 0.0, -0.6, 0.9]
init_base_height: 0.60
# Ideal-PD gains (N·m/rad, N·m·s/rad): at 80 / 2 the stance legs sag ~0.5 rad in a trot (docs/design.md §6).
kp: 200.0
kd: 5.0
