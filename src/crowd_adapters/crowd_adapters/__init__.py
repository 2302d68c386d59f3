"""Turning other trackers' messages into TrackedAgentArray.

The modules are imported one by one (`from crowd_adapters import adapter_node`); importing the package
loads none of them.
"""

__all__ = [
    "adapter_node", "conversions", "core", "hunav_node", "leg_tracker_node", "people_node",
    "spencer_node"
]
