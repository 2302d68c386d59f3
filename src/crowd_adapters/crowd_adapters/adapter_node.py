"""The one node shape of every adapter: read a tracker's topic, publish tracked_agents.

Each input message gives one TrackedAgentArray with the input's stamp and frame (an empty
list of people gives an empty array: nobody in view is an observation too). Entries that
cannot be used (non-finite numbers, repeated or invalid ids, empty names) are dropped and the
rest published; a message without a frame, or one the conversion refuses as a whole, is not
published. Either way one throttled warning line says what and why, and the node keeps running.
"""

from __future__ import annotations

from typing import Any, Generic, TypeVar

from crowd_msgs.msg import TrackedAgentArray
from crowd_wiring import topics
from crowd_wiring.ros_params import declare_config, refuse_unknown_parameters
from rclpy.node import Node

from . import conversions
from .core import Converted

C = TypeVar("C")

# Reliable, like every tracker these adapters read publishes; a deeper backlog would only be stale.
INPUT_QOS = topics.profile(topics.Qos.STATE)
OUTPUT_QOS = topics.profile(topics.Qos.STATE)
LOG_THROTTLE_S = 5.0


class TrackerAdapterNode(Node, Generic[C]):
    """Subclasses give the node name, the config, the input type and `convert`."""

    def __init__(self, name: str, default_config: C, input_type: type) -> None:
        super().__init__(name)
        self.config: C = declare_config(self, default_config)
        refuse_unknown_parameters(self)
        input_topic: str = self.config.input_topic  # type: ignore[attr-defined]
        output_topic: str = self.config.output_topic  # type: ignore[attr-defined]
        self.publisher = self.create_publisher(TrackedAgentArray, output_topic, OUTPUT_QOS)
        self.create_subscription(input_type, input_topic, self.on_input, INPUT_QOS)
        self.get_logger().info(f"{input_type.__name__} on {input_topic} -> TrackedAgentArray on {output_topic}")

    def convert(self, msg: Any, stamp_s: float) -> Converted:
        raise NotImplementedError

    def on_input(self, msg: Any) -> None:
        stamp_s = conversions.stamp_to_seconds(msg.header.stamp)
        if not msg.header.frame_id:
            self.warn(f"message at {stamp_s:.3f} s has no header.frame_id: refused")
            return
        try:
            converted = self.convert(msg, stamp_s)
        except (ValueError, OverflowError) as err:
            self.warn(f"message at {stamp_s:.3f} s refused: {err}")
            return
        if converted.problems:
            shown = "; ".join(converted.problems[:3])
            more = f" (+{len(converted.problems) - 3} more)" if len(converted.problems) > 3 else ""
            self.warn(f"message at {stamp_s:.3f} s: {shown}{more}")
        self.publisher.publish(conversions.agents_to_msg(msg.header, converted.agents))

    def warn(self, text: str) -> None:
        # One call site, so every kind of problem shares one throttle.
        self.get_logger().warning(text, throttle_duration_sec=LOG_THROTTLE_S)
