"""spencer_adapter: spencer_tracking_msgs/TrackedPersons -> crowd_msgs/TrackedAgentArray."""

from __future__ import annotations

from typing import Any

from crowd_wiring.config import parameter_defaults
from crowd_wiring.node_main import run_node
from spencer_tracking_msgs.msg import TrackedPersons

from . import conversions
from .adapter_node import TrackerAdapterNode
from .core import Converted, SpencerAdapterConfig, StableIdMap, convert_spencer


PARAMETERS = parameter_defaults(SpencerAdapterConfig)   # what the orchestrator checks a run against

class SpencerAdapterNode(TrackerAdapterNode[SpencerAdapterConfig]):
    def __init__(self) -> None:
        super().__init__("spencer_adapter", SpencerAdapterConfig(), TrackedPersons)
        self.ids = StableIdMap(self.config.forget_ids_after_s)

    def convert(self, msg: Any, stamp_s: float) -> Converted:
        return convert_spencer(conversions.spencer_tracks(msg), self.ids, stamp_s, self.config)


def main(args: list[str] | None = None) -> None:
    run_node(SpencerAdapterNode, "spencer_adapter", args=args)


if __name__ == "__main__":
    main()
