"""Errors of the crowd_bags package."""


class CrowdBagsError(ValueError):
    """A bag, recorder configuration or track file that cannot be used; the message names it."""
