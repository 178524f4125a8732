"""Terminations (falls): a tilt beyond `max_tilt_rad`, base contact and, where configured, thigh contact.
Time-outs (episode length, tile edge) are not terminations."""

from __future__ import annotations

import numpy as np

from legged_lbc.env_config import TerminationConfig
from legged_lbc.sim.state import RobotState


def terminated(state: RobotState, cfg: TerminationConfig) -> np.ndarray:
    """(N,) True where the episode ends in a fall."""
    out = state.gravity_b[:, 2] > -np.cos(cfg.max_tilt_rad)
    if cfg.base_contact:
        out |= state.base_contact
    if cfg.thigh_contact:
        out |= state.thigh_contact.any(axis=1)
    return out
