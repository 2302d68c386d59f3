"""Bags without ROS (write, read, recover), the recorder node that writes them, and the importer
that turns pedestrian track files into bags.

The modules are imported one by one (`from crowd_bags import bag`); importing the package
loads none of them.
"""

__all__ = ["bag", "errors", "import_tracks", "recorder_node", "recovery", "track_files"]
