"""Offline replay of bags as `ros2 bag record` writes them: leading-slash or remapped topics,
any tracker rate, no robot; a bag without usable tracks is a clear non-zero exit."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml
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


def walkers_file(path: Path, noise_m: float, people: int = 8, frames: int = 60) -> Path:
    """`frame id x y` lines: people walking straight at 1.2 m/s, positions with Gaussian noise, 0.4 s apart."""
    rng = np.random.default_rng(5)
    lines = []
    for person in range(people):
        heading = rng.uniform(-np.pi, np.pi)
        start = rng.uniform(-8.0, 8.0, 2)
        for frame in range(frames):
            x, y = start + 1.2 * 0.4 * frame * np.array([np.cos(heading), np.sin(heading)]) + rng.normal(0, noise_m, 2)
            lines.append(f"{frame} {person} {x:.4f} {y:.4f}")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_a_source_calibration_from_a_bag_sets_the_replays_likelihood(tmp_path):
    from crowd_bags.import_tracks import import_tracks
    from crowd_tools import calibrate

    found = {}
    for noise in (0.01, 0.2):
        bag_path = tmp_path / f"tracks_{noise}"
        import_tracks(walkers_file(tmp_path / f"walkers_{noise}.txt", noise), bag_path, progress=False)
        out = tmp_path / f"source_{noise}.yaml"
        assert calibrate.main(["--bag", str(bag_path), "--out", str(out)]) == 0
        parameters = yaml.safe_load(out.read_text())["estimator_node"]["ros__parameters"]
        assert set(parameters) == {"sigma_mps", "alpha", "error_correlation_steps"}
        assert all(np.isfinite(v) and v > 0 for v in parameters.values())
        found[noise] = parameters
    # noisier tracks: a wider speed term, a blunter heading term, errors less correlated
    assert found[0.2]["sigma_mps"] > 1.3 * found[0.01]["sigma_mps"]
    assert found[0.2]["alpha"] < found[0.01]["alpha"]
    assert found[0.2]["error_correlation_steps"] < found[0.01]["error_correlation_steps"]
    result = run_replay(str(tmp_path / "tracks_0.2"), "--out", str(tmp_path / "beliefs"),
                        "--params-file", str(tmp_path / "source_0.2.yaml"))
    assert result.returncode == 0, result.stderr
    assert calibrate.main(["--bag", str(tmp_path / "tracks_0.2"), "--out", str(tmp_path / "x.yaml"),
                           "--topic", "people"]) == 2         # no such topic: one line, nothing written
    assert not (tmp_path / "x.yaml").exists()
    # for another model, the file names it beside its scales, so a replay with it uses both
    walkers_out = tmp_path / "walkers.yaml"
    assert calibrate.main(["--bag", str(tmp_path / "tracks_0.2"), "--model", "walkers", "--out", str(walkers_out)]) == 0
    walkers = yaml.safe_load(walkers_out.read_text())["estimator_node"]["ros__parameters"]
    assert walkers["model_path"] == "walkers" and walkers["sigma_mps"] != found[0.2]["sigma_mps"]
