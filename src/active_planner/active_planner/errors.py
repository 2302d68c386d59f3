"""Errors of the planners."""


class PlannerError(ValueError):
    """A bad planner configuration or input; the message names the parameter."""
