"""A stand-in sim: after sim/start it publishes /clock and `chatter` for steps 0..max_steps
at 100 Hz, then exits 0, like sim_node does after max_steps."""

import sys

import rclpy
from builtin_interfaces.msg import Time
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from std_srvs.srv import Trigger

STEP_NS = 250_000_000


class Talker(Node):
    def __init__(self) -> None:
        super().__init__('talker')
        self.max_steps = self.declare_parameter('max_steps', 10).value
        self.seed = self.declare_parameter('seed', 0).value
        self.clock_pub = self.create_publisher(Clock, '/clock', 10)
        self.chatter_pub = self.create_publisher(String, 'chatter', 10)
        self.create_service(Trigger, 'sim/start', self.on_start)
        self.step = 0
        self.timer = None
        self.done = False

    def on_start(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success = self.timer is None
        if self.timer is None:
            self.timer = self.create_timer(0.01, self.on_tick)
        return response

    def on_tick(self) -> None:
        ns = self.step * STEP_NS
        self.clock_pub.publish(Clock(clock=Time(sec=ns // 10**9, nanosec=ns % 10**9)))
        self.chatter_pub.publish(String(data=f'seed {self.seed} step {self.step}'))
        self.step += 1
        self.done = self.step > self.max_steps


def main() -> None:
    rclpy.init()
    node = Talker()
    try:
        while rclpy.ok() and not node.done:
            rclpy.spin_once(node, timeout_sec=0.1)
        for publisher in (node.clock_pub, node.chatter_pub):
            publisher.wait_for_all_acked(Duration(seconds=1.0))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    sys.exit(0)


if __name__ == '__main__':
    main()
