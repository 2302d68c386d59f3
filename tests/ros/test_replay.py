"""Offline replay of bags as `ros2 bag record` writes them: leading-slash or remapped topics,
any tracker rate, no robot; a bag without usable tracks is a clear non-zero exit."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")
pytest.importorskip("crowd_msgs.msg", reason="the workspace is not built and sourced (make test)")
from crowd_msgs.msg import TrackedAgent, TrackedAgentArray  # noqa: E402
from crowd_bags import bag  # noqa: E402
from personality_estimator.replay import NO_USABLE_TRACKS_EXIT  # noqa: E402
from personality_estimator.conversions import stamp_from_seconds  # noqa: E402
from personality_estimator.units import T_H  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from test_time_base import orca_crowd  # noqa: E402

pytestmark = pytest.mark.ros
STEPS = 40


def write_tracks_bag(path: Path, topic: str, period_s: float, frame_id: str = "map", humans: int = 6) -> int:
    """A bag of one `topic` of an ORCA crowd's tracks every `period_s` (no robot); returns the messages."""
    positions, velocities, _ = orca_crowd(seed=2, humans=humans, steps=STEPS)
    times = np.arange(len(positions)) * 0.25
    stamps = np.arange(0.0, times[-1], period_s)
    with bag.BagWriter(path, [bag.TopicSpec(topic, "crowd_msgs/msg/TrackedAgentArray")]) as writer:
        for stamp in stamps:
            msg = TrackedAgentArray()
            msg.header.stamp, msg.header.frame_id = stamp_from_seconds(1.7e9 + stamp), frame_id
            for i in range(humans):
                agent = TrackedAgent(track_id=i + 100, radius_m=0.3)
                agent.pose.pose.position.x = float(np.interp(stamp, times, positions[:, i, 0]))
                agent.pose.pose.position.y = float(np.interp(stamp, times, positions[:, i, 1]))
                agent.twist.twist.linear.x = float(np.interp(stamp, times, velocities[:, i, 0]))
                agent.twist.twist.linear.y = float(np.interp(stamp, times, velocities[:, i, 1]))
                agent.pose.pose.orientation.w = 1.0
                msg.agents.append(agent)
            writer.write(topic, round((1.7e9 + stamp) * 1e9), serialize_message(msg))
    return len(stamps)


def run_replay(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "personality_estimator.replay", *args, "--no-progress"],
                          capture_output=True, text=True, timeout=240,
                          env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))


@pytest.mark.parametrize("period_s", [0.4, 1 / 16])
def test_slow_and_fast_tracker_bags_with_slash_topics_replay_to_scored_beliefs(tmp_path, period_s):
    write_tracks_bag(tmp_path / "in", "/tracked_agents", period_s)
    result = run_replay(str(tmp_path / "in"), "--out", str(tmp_path / "out"))
    assert result.returncode == 0, result.stderr
    assert "6 people scored" in result.stdout and "without the robot" in result.stdout
    beliefs = [m for _, _, m in bag.read_messages(tmp_path / "out", ["personality/beliefs"])]
    assert len(beliefs) >= STEPS * 0.9            # one per model step, whatever the tracker's rate
    assert {b.track_id for b in beliefs[-1].beliefs} == set(range(100, 106))
    assert min(b.num_updates for b in beliefs[-1].beliefs) >= (STEPS - T_H) * 0.85   # all but a padded start


def test_a_remapped_topic_is_read_and_other_frames_are_skipped(tmp_path):
    write_tracks_bag(tmp_path / "in", "/people/tracks", 0.25)
    assert run_replay(str(tmp_path / "in"), "--out", str(tmp_path / "out"),
                      "--topic", "tracked_agents:=/people/tracks").returncode == 0
    result = run_replay(str(tmp_path / "in"), "--out", str(tmp_path / "odom"), "--topic",
                        "tracked_agents:=/people/tracks", "--frame-id", "odom")
    assert result.returncode == NO_USABLE_TRACKS_EXIT
    assert "could be scored" in result.stderr and "in frame 'map', expected 'odom'" in result.stderr
    assert not (tmp_path / "odom").exists()


def test_a_bag_without_the_tracks_topic_says_which_topics_it_has(tmp_path):
    write_tracks_bag(tmp_path / "in", "/people", 0.25)
    result = run_replay(str(tmp_path / "in"), "--out", str(tmp_path / "out"))
    assert result.returncode == NO_USABLE_TRACKS_EXIT
    assert "has no 'tracked_agents' topic (topics: /people)" in result.stderr
