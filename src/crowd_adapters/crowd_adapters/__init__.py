"""Adapters from people trackers' messages to crowd_msgs/TrackedAgentArray."""
