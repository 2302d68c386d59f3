"""The simulator: ORCA humans with ground-truth personalities, the robot's motion and the sim node.

The modules are imported one by one (`from crowd_sim_node import conversions`); importing the package
loads none of them.
"""

__all__ = ["conversions", "errors", "motion", "orca", "orca_lp", "orca_obstacles", "realtime", "sim_node", "simulation"]
