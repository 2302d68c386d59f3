"""recorder: writes topics, as the raw CDR bytes they arrive in, into a rosbag2 MCAP bag.

Topic names in the bag are exactly those of the ``topics`` parameter (relative names stay
relative). Log times come from the messages' own stamps (see ``bag.LogTimeSource``), so a
lock-step run's bag is in simulation time; with ``use_sim_time`` an unstamped message that
arrives before the first stamp is logged at sim time 0 rather than at wall time. QoS: sensor
types best effort, latched types transient local, everything else reliable; depth 100 each,
so a lock-step run drops nothing.

The service ``~/ready`` (std_srvs/Trigger) succeeds once every topic has a matched
publisher: the orchestrator starts the sim only then, so step 0 is recorded too.
"""

from __future__ import annotations

import functools
import importlib

from crowd_wiring import topics
from crowd_wiring.node_main import run_node
from crowd_wiring.ros_params import refuse_unknown_parameters
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from . import bag
from .bag import BagWriter, TopicQos, TopicSpec
from .errors import CrowdBagsError

QOS_BY_CLASS = {
    TopicQos.RELIABLE: topics.profile(topics.Qos.STATE, depth=bag.RECORD_DEPTH),
    TopicQos.SENSOR: topics.profile(topics.Qos.SENSOR, depth=bag.RECORD_DEPTH),
    TopicQos.LATCHED: topics.profile(topics.Qos.LATCHED, depth=bag.RECORD_DEPTH),
}
READY_SERVICE = '~/ready'


def message_class(msgtype: str) -> type:
    """Return the rclpy message class of ``pkg/msg/Type``."""
    package, _, name = msgtype.split('/')
    try:
        cls: type = getattr(importlib.import_module(f'{package}.msg'), name)
    except (ImportError, AttributeError) as err:
        msg = f'topics: message type {msgtype!r} is not installed'
        raise CrowdBagsError(msg) from err
    return cls


PARAMETERS = {'bag_path': '', 'topics': []}   # what the orchestrator checks a run against


class RecorderNode(Node):
    """Subscribes raw to every configured topic and appends each message to the bag."""

    def __init__(self) -> None:
        # No rosout: the closing log line comes after a signal has shut the context down.
        super().__init__('recorder', enable_rosout=False)
        bag_path = self.declare_parameter('bag_path', '', ParameterDescriptor(
            description='rosbag2 directory to create (must not exist)', read_only=True)).value
        topic_texts = self.declare_parameter('topics', Parameter.Type.STRING_ARRAY,
                                        ParameterDescriptor(
            description="topics to record, each 'name:pkg/msg/Type'", read_only=True)).value
        refuse_unknown_parameters(self)
        if not bag_path:
            msg = 'bag_path: must name the bag directory to create'
            raise CrowdBagsError(msg)
        if not topic_texts:
            msg = 'topics: must list at least one topic'
            raise CrowdBagsError(msg)
        specs = [bag.parse_topic_spec(text) for text in topic_texts]
        classes = [message_class(spec.msgtype) for spec in specs]
        self.writer = BagWriter(bag_path, specs)
        self.writer.open()
        self.times = bag.LogTimeSource(self.writer.typestore, specs, self._now_ns)
        self.recorded = {
            spec.name: self.create_subscription(
                cls, spec.name, functools.partial(self.on_message, spec),
                QOS_BY_CLASS[spec.qos], raw=True)
            for spec, cls in zip(specs, classes)
        }
        self.create_service(Trigger, READY_SERVICE, self.on_ready)
        # Flush on wall time even while nothing arrives, so a kill loses at most about 1 s.
        self.create_timer(self.writer.flush_period_s, self.writer.flush,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f'recording {len(specs)} topics to {bag_path}')

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def on_ready(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Succeed once every recorded topic has a matched publisher."""
        unmatched = [name for name, sub in self.recorded.items() if not sub.get_publisher_count()]
        response.success = not unmatched
        response.message = ('every topic has a publisher' if response.success else
                            'no publisher matched on ' + ', '.join(unmatched))
        return response

    def on_message(self, spec: TopicSpec, data: bytes) -> None:
        """Append one raw message."""
        self.writer.write(spec.name, self.times.log_time_ns(spec.name, data), data)

    def close(self) -> None:
        """Close the bag (summary and metadata.yaml) and log the counts."""
        self.writer.close()
        counts = ', '.join(f'{name}={count}' for name, count in self.writer.counts.items())
        self.get_logger().info(f'closed {self.writer.path}: {counts}')


def main(args: list[str] | None = None) -> None:
    """Run the recorder until SIGINT/SIGTERM, then close the bag cleanly."""
    run_node(RecorderNode, 'recorder', fatal=(CrowdBagsError, ValueError), on_exit=RecorderNode.close, args=args)


if __name__ == '__main__':
    main()
