"""people_adapter: people_msgs/People (string names) -> crowd_msgs/TrackedAgentArray."""

from __future__ import annotations

from typing import Any

from people_msgs.msg import People
from crowd_wiring.config import parameter_defaults
from crowd_wiring.node_main import run_node

from . import conversions
from .adapter_node import TrackerAdapterNode
from .core import Converted, PeopleAdapterConfig, StableIdMap, convert_people


PARAMETERS = parameter_defaults(PeopleAdapterConfig)   # what the orchestrator checks a run against

class PeopleAdapterNode(TrackerAdapterNode[PeopleAdapterConfig]):
    def __init__(self) -> None:
        super().__init__("people_adapter", PeopleAdapterConfig(), People)
        self.ids = StableIdMap(self.config.forget_ids_after_s)

    def convert(self, msg: Any, stamp_s: float) -> Converted:
        return convert_people(conversions.named_people(msg), self.ids, stamp_s, self.config)


def main(args: list[str] | None = None) -> None:
    run_node(PeopleAdapterNode, "people_adapter", args=args)


if __name__ == "__main__":
    main()
