"""hunav_adapter: hunav_msgs/Agents (HuNavSim's human_states) -> crowd_msgs/TrackedAgentArray."""

from __future__ import annotations

from typing import Any

from hunav_msgs.msg import Agents
from crowd_wiring.config import parameter_defaults
from crowd_wiring.node_main import run_node

from . import conversions
from .adapter_node import TrackerAdapterNode
from .core import Converted, HunavAdapterConfig, convert_hunav


PARAMETERS = parameter_defaults(HunavAdapterConfig)   # what the orchestrator checks a run against

class HunavAdapterNode(TrackerAdapterNode[HunavAdapterConfig]):
    def __init__(self) -> None:
        super().__init__("hunav_adapter", HunavAdapterConfig(), Agents)

    def convert(self, msg: Any, stamp_s: float) -> Converted:
        return convert_hunav(conversions.hunav_agents(msg), self.config)


def main(args: list[str] | None = None) -> None:
    run_node(HunavAdapterNode, "hunav_adapter", args=args)


if __name__ == "__main__":
    main()
