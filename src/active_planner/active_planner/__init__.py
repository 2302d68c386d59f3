"""Planning the robot's motion to learn personalities: candidates, rollout, costs, planner and
patrol nodes.

The modules are imported one by one (`from active_planner import bezier`); importing the package
loads none of them.
"""

__all__ = [
    "bezier", "comfort", "conversions", "costs", "coverage", "crowd_features", "drive",
    "errors", "goals", "input_pairing", "model_ops", "patrol", "patrol_node", "planner", "planner_io",
    "planner_node", "planner_node_config", "rollout", "routes", "seek"
]
