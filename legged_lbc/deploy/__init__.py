"""Deployment: what runs on the robot's computer (numpy + onnxruntime only; no torch, MuJoCo or Pinocchio).

    contract.py  the ONNX metadata schema (keys, meanings, version), shared by the exporter and the runner
    runner.py    `PolicyRunner`: raw sensor readings → observation → history → network → FTG + IK → joint targets
    export.py    checkpoint → ONNX with metadata, checked against PyTorch (torch side; scripts/export_onnx.py)

Importing this package imports nothing: names load on first access, and `PolicyRunner` never pulls in torch.
"""

_LAZY = {
    "PolicyRunner": "runner", "SensorError": "runner", "load_session": "runner",
    "ContractError": "contract", "PolicyMetadata": "contract", "METADATA_KEY": "contract",
    "METADATA_SCHEMA": "contract", "FORMAT_VERSION": "contract", "parse_metadata": "contract",
    "export_onnx": "export", "ExportError": "export",
}

__all__ = list(_LAZY)


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"legged_lbc.deploy.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'legged_lbc.deploy' has no attribute '{name}'")
