"""Estimating personalities: the behaviour model, the batched belief filter, its node, and the
offline replay of a bag through the same core.

The modules are imported one by one (`from personality_estimator import belief`); importing the package
loads none of them.
"""

__all__ = [
    "belief", "conversions", "errors", "estimator", "estimator_node", "features",
    "geometry", "goal_headings", "likelihood", "maps", "model", "observation", "pairing", "personality",
    "replay", "resample", "scenarios", "tracks", "train", "training_set", "units"
]
