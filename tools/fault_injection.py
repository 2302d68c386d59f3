"""Inject faults into a live estimator + planner graph and print what each did.

    source tools/env.sh && python tools/fault_injection.py [--out /tmp/faults]

Starts estimator_node and planner_node as processes in a ROS domain of their own (as the
orchestrator does), drives them from an in-process peer with tracked people and odometry
stamped near the wall clock, injects one fault per case and prints a table
case | expected | observed | ok. Exit status 1 when a case does not behave as expected.
Node logs stay under --out.
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import rclpy
from crowd_msgs.msg import CrowdCategoryProportions, PersonalityBeliefArray, TrackedAgent, TrackedAgentArray
from crowd_tools import orchestrate
from crowd_sim_node.simulation import SimConfig, Simulation
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from personality_estimator.conversions import stamp_from_seconds
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

STEP_S = 0.25
START_TIMEOUT_S = 90.0


@dataclass
class Outcome:
    case: str
    expected: str
    observed: str
    ok: bool


class Peer:
    """The injector: publishes tracks and odometry, collects beliefs, proportions and commands."""

    def __init__(self, domain_id: int) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("fault_injector", context=self.context, enable_rosout=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.tracks = self.node.create_publisher(TrackedAgentArray, "tracked_agents", 10)
        self.odometry = self.node.create_publisher(Odometry, "robot/odom", 10)
        self.beliefs: list[PersonalityBeliefArray] = []
        self.proportions: list[CrowdCategoryProportions] = []
        self.commands: list[Twist] = []
        self.node.create_subscription(PersonalityBeliefArray, "personality/beliefs", self.beliefs.append, 100)
        self.node.create_subscription(CrowdCategoryProportions, "personality/crowd_proportions",
                                      self.proportions.append, 100)
        self.node.create_subscription(Twist, "cmd_vel", self.commands.append, 100)

    def spin(self, seconds: float, until: Callable[[], bool] = lambda: False) -> bool:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)
            if until():
                return True
        return until()

    def step(self, stamp_s: float, people: int = 3, frame: str = "map", odometry: bool = True,
             nan: bool = False) -> None:
        """One instant: `people` walking along x, the robot at the origin."""
        msg = TrackedAgentArray()
        msg.header.stamp, msg.header.frame_id = stamp_from_seconds(stamp_s), frame
        for i in range(people):
            agent = TrackedAgent(track_id=i + 1, radius_m=0.3)
            agent.pose.pose.position.x = math.nan if nan and i == 0 else 1.2 * (stamp_s % 100.0) - 20.0 + 0.1 * i
            agent.pose.pose.position.y = 2.0 * i + 1.0
            agent.pose.pose.orientation.w = 1.0
            agent.twist.twist.linear.x = 1.2
            msg.agents.append(agent)
        self.tracks.publish(msg)
        if odometry:
            odom = Odometry()
            odom.header.stamp, odom.header.frame_id, odom.child_frame_id = msg.header.stamp, frame, "base_link"
            odom.pose.pose.orientation.w = 1.0
            self.odometry.publish(odom)
        self.spin(0.05)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def belief_stamps(peer: Peer) -> list[float]:
    return [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in peer.beliefs]


def walk(peer: Peer, start_s: float, steps: int, **kwargs: object) -> float:
    for k in range(steps):
        peer.step(start_s + k * STEP_S, **kwargs)
    peer.spin(1.0)
    return start_s + steps * STEP_S


def run_process(command: list[str], env: dict[str, str], timeout_s: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout_s, env=env)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(tempfile.mkdtemp(prefix="faults-")))
    args = parser.parse_args(argv)
    outcomes: list[Outcome] = []
    with orchestrate.allocate_domain_id() as lease:
        env = orchestrate.node_env(lease.domain_id)
        nodes = [orchestrate.start_node("estimator_node", [sys.executable, "-m", "personality_estimator.estimator_node"],
                                        args.out / "estimator_node.log", env, [lease.fileno()]),
                 orchestrate.start_node("planner_node", [sys.executable, "-m", "active_planner.planner_node"],
                                        args.out / "planner_node.log", env, [lease.fileno()])]
        peer = Peer(lease.domain_id)
        try:
            ready = peer.spin(START_TIMEOUT_S, lambda: peer.tracks.get_subscription_count() >= 2 and
                              peer.node.count_publishers("cmd_vel") > 0 and
                              peer.node.count_publishers("personality/beliefs") > 0)
            if not ready:
                raise SystemExit("the graph did not come up; logs under " + str(args.out))
            outcomes += live_cases(peer)
            outcomes.append(sigint_case(nodes[1], peer))
        finally:
            peer.close()
            for node in nodes:
                orchestrate.stop_node(node, 5.0)
        outcomes += process_cases(env, args.out)
    outcomes.append(command_overflow_case())
    width = [max(len(getattr(o, f)) for o in outcomes) for f in ("case", "expected", "observed")]
    print(f"{'case':<{width[0]}} | {'expected':<{width[1]}} | {'observed':<{width[2]}} | ok")
    print("-" * (sum(width) + 14))
    for o in outcomes:
        print(f"{o.case:<{width[0]}} | {o.expected:<{width[1]}} | {o.observed:<{width[2]}} | {'yes' if o.ok else 'NO'}")
    print(f"logs: {args.out}")
    return 0 if all(o.ok for o in outcomes) else 1


def live_cases(peer: Peer) -> list[Outcome]:
    out = []
    now = time.time()
    # Stamps from two minutes ago on: the reused-id case jumps 61 s ahead and must stay behind the clock.
    t = walk(peer, math.floor((now - 120.0) / STEP_S) * STEP_S, 8)

    before = len(peer.beliefs)
    peer.step(now + 1e6)                                          # 11.6 days ahead
    t = walk(peer, t, 6)
    later = [s for s in belief_stamps(peer)[before:] if s < now + 1e5]
    out.append(Outcome("future-stamped tracks + odometry", "refused; later steps still estimated",
                       f"{len(later)} belief arrays after it, none stamped in the future "
                       f"({len(peer.beliefs) - before - len(later)})", len(later) >= 5 and
                       len(peer.beliefs) - before == len(later)))

    commands_before = len(peer.commands)
    t = walk(peer, t, 4)
    out.append(Outcome("planner after a future odometry", "keeps answering each odometry",
                       f"{len(peer.commands) - commands_before} commands for 4 odometries",
                       len(peer.commands) - commands_before == 4))

    before = len(peer.beliefs)
    peer.step(t, nan=True)
    t = walk(peer, t + STEP_S, 4)
    out.append(Outcome("NaN position", "that message refused, the next estimated",
                       f"{len(peer.beliefs) - before} belief arrays for 4 good steps (+ the refused one's step "
                       "interpolated)", len(peer.beliefs) - before >= 4))

    before = len(peer.beliefs)
    peer.step(t, frame="odom")
    t = walk(peer, t + STEP_S, 3)
    out.append(Outcome("tracks in frame odom", "refused, the others estimated",
                       f"{len(peer.beliefs) - before} belief arrays for 3 good steps", len(peer.beliefs) - before >= 3))

    before = len(peer.beliefs)
    for k in range(8):                                             # a simulator at dt 0.5 s
        peer.step(t + 2 * k * STEP_S)
    t += 16 * STEP_S
    peer.spin(1.0)
    updates = [b.num_updates for b in peer.beliefs[-1].beliefs] if peer.beliefs else []
    out.append(Outcome("tracks every 0.5 s (dt mismatch)", "put on the 0.25 s steps, scored",
                       f"{len(peer.beliefs) - before} belief arrays for 8 messages; num_updates {updates}",
                       len(peer.beliefs) - before >= 14))

    before = len(peer.beliefs)
    started = time.monotonic()
    peer.step(t, people=5000)
    t = walk(peer, t + STEP_S, 2)
    answered = peer.spin(30.0, lambda: len(peer.beliefs) - before >= 3)
    elapsed = time.monotonic() - started
    sizes = [len(m.beliefs) for m in peer.beliefs[before:]]
    out.append(Outcome("one 5,000-person message", "at most max_agents (200) kept, nodes stay responsive",
                       f"next beliefs within {elapsed:.1f} s; sizes {sizes[:3]}", answered and max(sizes) <= 200))

    before = len(peer.beliefs)
    t = walk(peer, t + 61.0, 3)                                    # the same ids after 61 s: new people
    updates = [b.num_updates for b in peer.beliefs[-1].beliefs] if len(peer.beliefs) > before else []
    out.append(Outcome("ids reused after 61 s", "forgotten (forget_after_s 60): beliefs restart",
                       f"num_updates {updates}", bool(updates) and max(updates) <= 3))
    return out


def sigint_case(planner: orchestrate.NodeProcess, peer: Peer) -> Outcome:
    before = len(peer.commands)
    started = time.monotonic()
    how = orchestrate.stop_node(planner, 5.0)
    elapsed = time.monotonic() - started
    peer.spin(1.0)
    zero = len(peer.commands) > before and peer.commands[-1].linear.x == 0.0 and peer.commands[-1].angular.z == 0.0
    return Outcome("SIGINT to the planner", "stops on SIGINT within the grace time, zero command sent",
                   f"{how} after {elapsed:.2f} s, exit {planner.process.returncode}, zero command {zero}",
                   how == "SIGINT" and planner.process.returncode == 0 and zero)


def process_cases(env: dict[str, str], out_dir: Path) -> list[Outcome]:
    out = []
    done = run_process([sys.executable, "-m", "personality_estimator.estimator_node", "--ros-args",
                        "-p", "crowd_levle:=true"], env)
    last = (done.stderr.strip().splitlines() or [""])[-1]
    out.append(Outcome("misspelt parameter crowd_levle", "the node stops, naming crowd_level",
                       f"exit {done.returncode}: {last[:90]}", done.returncode == 2 and "crowd_level" in last))
    done = run_process([sys.executable, "-m", "crowd_tools.orchestrate", "--steps", "3", "--out-dir",
                        str(out_dir / "runs"), "--set", "estimator_node.crowd_levle=true"], env)
    last = (done.stdout + done.stderr).strip().splitlines()[-1] if (done.stdout + done.stderr).strip() else ""
    started = (out_dir / "runs").exists() and any((out_dir / "runs").iterdir())
    out.append(Outcome("misspelt --set in a run", "refused before any node starts",
                       f"exit {done.returncode}, run directory created {started}: {last[:70]}",
                       done.returncode != 0 and not started and "crowd_level" in last))
    return out


def command_overflow_case() -> Outcome:
    sim = Simulation(SimConfig(num_humans=0, seed=0))
    start = sim.robot_position.copy()
    sim.step(np.array([1e308, 1e308]), 0.0)
    speed = float(np.linalg.norm(sim.robot_position - start) / STEP_S)
    return Outcome("1e308 m/s command (simulation core)", "clipped to the robot's 1.5 m/s",
                   f"moved at {speed:.3f} m/s", abs(speed - 1.5) < 1e-6)


if __name__ == "__main__":
    sys.exit(main())
