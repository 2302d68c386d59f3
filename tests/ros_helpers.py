"""Helpers of the in-process node tests (and of benchmarks/bench_live_latency.py)."""

import math
import threading
import time

import numpy as np
from builtin_interfaces.msg import Time
from crowd_msgs.msg import (Pen, PersonalityBelief, PersonalityBeliefArray, PersonalityGrid, TrackedAgent,
                            TrackedAgentArray)
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from personality_estimator import personality
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from std_msgs.msg import Header


def spin_until(executor, condition, timeout_s: float = 20.0) -> bool:
    """Spin until `condition()` holds (True) or `timeout_s` passes (False)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)
        if condition():
            return True
    return False


class LiveRobot:
    """A live robot's inputs on the wall clock, for the planner in `sync: latest`: odometry at
    `odometry_hz` (the robot moves by the commands it gets), tracked agents and their beliefs at
    `tracks_hz`, all stamped with time.time(); records each TwistStamped command's latency
    (arrival minus the stamp of the odometry it answers). Spins in a thread of its own, so its
    rates hold while the planner computes."""

    def __init__(self, start, odometry_hz: float = 20.0, tracks_hz: float = 15.0, walkers: int = 4) -> None:
        self.node = Node("live_robot")
        qos = QoSProfile(depth=10)
        self.odom_pub = self.node.create_publisher(Odometry, "robot/odom", qos)
        self.tracks_pub = self.node.create_publisher(TrackedAgentArray, "tracked_agents", qos)
        self.beliefs_pub = self.node.create_publisher(PersonalityBeliefArray, "personality/beliefs", qos)
        self.grid_pub = self.node.create_publisher(PersonalityGrid, "personality/grid",
                                                   QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.node.create_subscription(TwistStamped, "cmd_vel", self.on_command, qos)
        grid = personality.representative_grid(27, 0)
        self.grid_pub.publish(PersonalityGrid(header=Header(frame_id="map"), labels=[""] * len(grid), prior="live",
                                              personalities=[Pen(p=float(g[0]), e=float(g[1]), n=float(g[2])) for g in grid]))
        self.position, self.yaw = np.asarray(start, dtype=float).copy(), 0.0
        self.command = np.zeros(3)
        rng = np.random.default_rng(0)
        self.people = self.position + rng.uniform(-4.0, 4.0, (walkers, 2))
        self.people_velocities = rng.normal(0.0, 0.8, (walkers, 2))
        self.last_odometry_s = self.last_tracks_s = time.time()
        self.latencies: list[tuple[float, float]] = []      # (arrival wall s, latency s)
        self.odometries = 0
        self.commands = 0                                    # every command, warm-up included
        self.node.create_timer(1.0 / odometry_hz, self.publish_odometry)
        self.node.create_timer(1.0 / tracks_hz, self.publish_tracks)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.running = True
        self.thread = threading.Thread(target=self._spin, daemon=True)

    def _spin(self) -> None:
        while self.running:
            self.executor.spin_once(timeout_sec=0.01)

    def start(self) -> None:
        self.thread.start()

    def stop(self) -> None:
        self.running = False
        self.thread.join()
        self.executor.shutdown()
        self.node.destroy_node()

    @staticmethod
    def _stamp(now: float):
        return Time(sec=int(now), nanosec=int((now % 1.0) * 1e9))

    def on_command(self, msg) -> None:
        self.commands += 1
        now = time.time()
        self.latencies.append((now, now - (msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)))
        self.command = [msg.twist.linear.x, msg.twist.linear.y, msg.twist.angular.z]

    def publish_odometry(self) -> None:
        now = time.time()
        dt, self.last_odometry_s = now - self.last_odometry_s, now
        vx, vy, wz = self.command
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        self.position = self.position + dt * np.array([c * vx - s * vy, s * vx + c * vy])
        self.yaw += wz * dt
        msg = Odometry(header=Header(stamp=self._stamp(now), frame_id="map"), child_frame_id="base_link")
        msg.pose.pose.position.x, msg.pose.pose.position.y = float(self.position[0]), float(self.position[1])
        msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = math.sin(self.yaw / 2), math.cos(self.yaw / 2)
        msg.twist.twist.linear.x, msg.twist.twist.linear.y, msg.twist.twist.angular.z = vx, vy, wz
        self.odom_pub.publish(msg)
        self.odometries += 1

    def publish_tracks(self) -> None:
        now = time.time()
        dt, self.last_tracks_s = now - self.last_tracks_s, now
        self.people = self.people + dt * self.people_velocities
        outside = np.abs(self.people) > 16.0          # walk back into the room
        self.people_velocities[outside] *= -1.0
        header = Header(stamp=self._stamp(now), frame_id="map")
        agents = []
        for track_id, (p, v) in enumerate(zip(self.people, self.people_velocities)):
            agent = TrackedAgent(track_id=track_id, radius_m=0.3)
            agent.pose.pose.position.x, agent.pose.pose.position.y = float(p[0]), float(p[1])
            agent.twist.twist.linear.x, agent.twist.twist.linear.y = float(v[0]), float(v[1])
            agents.append(agent)
        self.tracks_pub.publish(TrackedAgentArray(header=header, agents=agents))
        beliefs = [PersonalityBelief(track_id=i, probabilities=np.full(27, 1 / 27, dtype=np.float32))
                   for i in range(len(agents))]
        self.beliefs_pub.publish(PersonalityBeliefArray(header=header, beliefs=beliefs))


def latency_summary(latencies: list[tuple[float, float]], window_s: float) -> dict[str, float]:
    """p50 / p95 / max command latency (s) over the whole run, p95 over its first `window_s` and p50 and p95
    over its last."""
    arrivals = np.array([a for a, _ in latencies])
    values = np.array([v for _, v in latencies])
    first = values[arrivals <= arrivals[0] + window_s]
    last = values[arrivals >= arrivals[-1] - window_s]
    return {"commands": len(values), "p50_s": float(np.percentile(values, 50)), "p95_s": float(np.percentile(values, 95)),
            "max_s": float(values.max()), "p95_first_s": float(np.percentile(first, 95)),
            "p50_last_s": float(np.percentile(last, 50)), "p95_last_s": float(np.percentile(last, 95))}
