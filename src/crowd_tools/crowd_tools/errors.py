"""Errors of the crowd_tools package."""


class CrowdToolsError(ValueError):
    """A bad run configuration, preset or input of the tooling; the message names it."""
