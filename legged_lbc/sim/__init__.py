"""Simulation: the robot model (MjSpec from the URDF, Pinocchio on the same file), batched MuJoCo physics,
the robot state read from it, and leg kinematics."""
