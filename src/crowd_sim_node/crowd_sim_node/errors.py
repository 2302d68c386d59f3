"""Errors of the crowd simulator."""


class CrowdSimError(ValueError):
    """A bad simulator configuration or input; the message names the parameter."""
