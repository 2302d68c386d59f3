"""Comfort mode (user studies): the information weight backs off while the robot is near the user.

    m_r <- m_r + boost            when |p_R - p_user| < radius (0.45 d_H)
    m_r <- max(0, m_r - decay)    otherwise (also while the user is not tracked)
    w_active = w_base * max(0, 1 - m_r / m_tilde)

The paper gives boost = 2, decay = 0.3 and radius = 0.45 d_H but no m_tilde; settled:
m_tilde = 20, so about ten steps near the user switch the information term off and it
comes back over about 67 steps (17 s) away from them.
"""

from __future__ import annotations

from dataclasses import dataclass

from crowd_wiring.config import param
from personality_estimator.units import D_H_M

from .errors import require_positive


@dataclass(frozen=True)
class ComfortConfig:
    """Comfort-mode schedule (field names double as planner-node ROS parameters)."""

    user_track_id: int = param(-1, "comfort mode: track id of the user whose comfort counts (-1 = nobody)")
    comfort_radius_m: float = param(0.45 * D_H_M, "comfort mode: m_r grows while the robot is closer than this to the user (m)")
    comfort_boost: float = param(2.0, "comfort mode: m_r increase per step near the user")
    comfort_decay: float = param(0.3, "comfort mode: m_r decrease per step away from the user")
    comfort_margin: float = param(20.0, "comfort mode: m_tilde, the m_r at which w_active reaches 0")

    def validate(self) -> None:
        require_positive(self, ("comfort_radius_m", "comfort_boost", "comfort_decay", "comfort_margin"))


class ComfortSchedule:
    """The m_r state and the w_active it allows."""

    def __init__(self, config: ComfortConfig) -> None:
        config.validate()
        self.config = config
        self.m_r = 0.0

    def update(self, user_distance_m: float | None, base_weight: float) -> float:
        """Advance m_r one step (None: the user is not in view) and return w_active."""
        c = self.config
        if user_distance_m is not None and user_distance_m < c.comfort_radius_m:
            self.m_r += c.comfort_boost
        else:
            self.m_r = max(0.0, self.m_r - c.comfort_decay)
        return base_weight * max(0.0, 1.0 - self.m_r / c.comfort_margin)

    def reset(self) -> None:
        self.m_r = 0.0
