"""The wiring every node shares: the graph's topic names and QoS profiles, configs as frozen
dataclasses with described fields, declared as ROS parameters, and the one main() of every node.

The modules are imported one by one (`from crowd_wiring import config`); importing the package
loads none of them.
"""

__all__ = ["config", "node_main", "ros_params", "topics"]
