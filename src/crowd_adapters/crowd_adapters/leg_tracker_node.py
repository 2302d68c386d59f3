"""leg_tracker_adapter: leg_tracker/PersonArray (poses only) -> crowd_msgs/TrackedAgentArray,
with velocities from a per-person constant-velocity filter."""

from __future__ import annotations

from typing import Any

from leg_tracker.msg import PersonArray
from crowd_wiring.config import parameter_defaults
from crowd_wiring.node_main import run_node

from . import conversions
from .adapter_node import TrackerAdapterNode
from .core import ConstantVelocityFilter, Converted, LegTrackerAdapterConfig, convert_pose_only


PARAMETERS = parameter_defaults(LegTrackerAdapterConfig)   # what the orchestrator checks a run against

class LegTrackerAdapterNode(TrackerAdapterNode[LegTrackerAdapterConfig]):
    def __init__(self) -> None:
        super().__init__("leg_tracker_adapter", LegTrackerAdapterConfig(), PersonArray)
        self.velocity_filter = ConstantVelocityFilter(self.config.filter_alpha, self.config.filter_beta,
                                                      self.config.max_gap_s)

    def convert(self, msg: Any, stamp_s: float) -> Converted:
        return convert_pose_only(conversions.pose_people(msg), self.velocity_filter, stamp_s, self.config)


def main(args: list[str] | None = None) -> None:
    run_node(LegTrackerAdapterNode, "leg_tracker_adapter", args=args)


if __name__ == "__main__":
    main()
