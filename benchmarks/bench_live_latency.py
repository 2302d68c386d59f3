"""Command latency of planner_node with live-rate inputs (sync latest), the shipped model, K = 64.

Run (in the workspace environment, `source tools/env.sh`):
    python benchmarks/bench_live_latency.py [--duration 60] [--walkers 10]
Writes benchmarks/results/live_latency.json. A second thread plays the robot: odometry at 20 Hz
(moving by the commands it gets) and tracked agents with uniform beliefs at 15 Hz, stamped
from the wall clock (tests/ros_helpers.LiveRobot, the slow test's). Latency: a TwistStamped
command's arrival minus the stamp of the odometry it answers. Target: p95 <= time_budget_s +
one odometry period, and no growth between the first and the last 10 s.
"""

from __future__ import annotations

import argparse
import os
import sys

import _common

sys.path.insert(0, str(_common.REPO_ROOT / "tests"))

import rclpy  # noqa: E402
from active_planner.planner_node import PlannerNode  # noqa: E402
from crowd_tools.orchestrate_processes import allocate_domain_id  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from ros_helpers import LiveRobot, latency_summary, spin_until  # noqa: E402

ODOMETRY_HZ, TRACKS_HZ = 20.0, 15.0
WINDOW_S = 10.0
START = (10.8, -10.8)       # the room's first waypoint


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=60.0, help="measured seconds (after warm-up)")
    parser.add_argument("--walkers", type=int, default=10)
    parser.add_argument("--budget", type=float, default=0.25, help="time_budget_s (s)")
    args = parser.parse_args()
    lease = allocate_domain_id()          # a domain of its own: no other run's topics
    os.environ["ROS_DOMAIN_ID"] = str(lease.domain_id)
    rclpy.init(args=["--ros-args", "-p", "sync:=latest", "-p", "command_type:=twist_stamped",
                     "-p", f"time_budget_s:={args.budget}"])
    planner = PlannerNode()
    live = LiveRobot(START, ODOMETRY_HZ, TRACKS_HZ, args.walkers)
    executor = SingleThreadedExecutor()
    executor.add_node(planner)
    live.start()
    try:
        if not spin_until(executor, lambda: planner.num_personalities > 1 and len(live.latencies) > 0):
            raise SystemExit("the planner never answered (no grid or no command within 20 s)")
        live.latencies.clear()
        dropped_before, published_before = planner.dropped_odometries, live.odometries
        spin_until(executor, lambda: False, timeout_s=args.duration)
        dropped, published = planner.dropped_odometries - dropped_before, live.odometries - published_before
    finally:
        live.stop()
        executor.shutdown()
        planner.destroy_node()
        rclpy.try_shutdown()
    summary = latency_summary(live.latencies, WINDOW_S)
    bound = args.budget + 1.0 / ODOMETRY_HZ
    row = {"duration_s": args.duration, "walkers": args.walkers, **{k: round(v, 4) if isinstance(v, float) else v
                                                                      for k, v in summary.items()},
           "odometries": published, "dropped": dropped, "bound_s": bound}
    _common.print_table([row])
    print(f"target: p95 <= {bound:.3f} s ({'met' if summary['p95_s'] <= bound else 'NOT met'}); "
          f"p95 first {WINDOW_S:.0f} s {summary['p95_first_s']:.3f} s, last {summary['p95_last_s']:.3f} s")
    path = _common.write_result("live_latency", [row], {
        "sync": "latest", "command_type": "twist_stamped", "time_budget_s": args.budget, "odometry_hz": ODOMETRY_HZ,
        "tracks_hz": TRACKS_HZ, "model": "shipped", "num_samples": 64,
        "latency": "TwistStamped arrival minus its odometry's stamp, wall clock"})
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
