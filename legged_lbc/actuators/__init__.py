"""Actuator models: joint targets → joint torques, evaluated every physics step for all envs × joints.

The torch-based models (network, reference) load lazily on first attribute access, so importing this
package stays torch-free for the deployment runner.
"""

from legged_lbc.actuators.base import Actuator, ActuatorConfig, make_actuator
from legged_lbc.actuators.pd import PDActuator
from legged_lbc.actuators.sea import SEAActuator, SEAConfig

_LAZY = {
    "ActuatorNet": "network", "NetActuator": "network", "fit_actuator_net": "network",
    "fit_pd_baseline": "network", "save_actuator_net": "network", "load_actuator_net": "network",
    "load_log": "network", "validate_log": "network", "make_split": "network",
    "ReferenceMLPActuator": "reference", "ReferenceLSTMActuator": "reference",
    "load_reference_mlp": "reference", "load_reference_lstm": "reference",
}

__all__ = ["Actuator", "ActuatorConfig", "PDActuator", "SEAActuator", "SEAConfig", "make_actuator", *_LAZY]


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"legged_lbc.actuators.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'legged_lbc.actuators' has no attribute '{name}'")
