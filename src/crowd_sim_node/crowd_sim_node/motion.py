"""Choosing the humans' motion model by name (the learned model plugs in here)."""

from __future__ import annotations

from .errors import CrowdSimError
from .simulation import MotionModel, OrcaMotion, SimConfig


def make_motion_model(config: SimConfig, model_path: str = "") -> MotionModel:
    """The motion model `config.motion_model` names."""
    if config.motion_model == "orca":
        return OrcaMotion()
    raise CrowdSimError(f"motion_model: {config.motion_model!r} is not available yet")
