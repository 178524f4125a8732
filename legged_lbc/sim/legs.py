"""The quadruped's structure, written once: four legs in canonical order, three joints each (HAA, HFE, KFE).
Plain constants (no MuJoCo), so the deploy runner's kinematics can import them."""

LEGS = ("LF", "RF", "LH", "RH")
"""Canonical leg order (left/right front, left/right hind)."""
JOINTS_PER_LEG = 3
"""Hip abduction/adduction, hip flexion/extension, knee flexion/extension."""
NUM_JOINTS = len(LEGS) * JOINTS_PER_LEG
FTG_ACTIONS_PER_LEG = 4
"""Motion-primitive action per leg: a frequency offset and a 3-D foot-position residual."""
