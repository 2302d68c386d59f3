"""Errors of the planners."""

import math
from collections.abc import Iterable


class PlannerError(ValueError):
    """A bad planner configuration or input; the message names the parameter."""


def require_positive(config: object, names: Iterable[str]) -> None:
    """Raise PlannerError naming the first of `config`'s fields `names` that is not finite and > 0."""
    for name in names:
        value = getattr(config, name)
        if not (math.isfinite(value) and value > 0):
            raise PlannerError(f"{name}: must be finite and > 0, got {value}")
