"""Deployment: what runs on the robot's computer (numpy + onnxruntime only; no torch, MuJoCo or Pinocchio)."""
