"""Replay a recorded bag's tracked agents through the personality estimator, offline.

    python -m personality_estimator.replay BAG --out OUT [--topic tracked_agents:=/people/tracks]
        [--no-robot] [--frame-id map] [--set likelihood=cosine]

Reads the tracks (`tracked_agents`) and the robot's odometry (`robot/odom`) from the bag,
named with or without a leading slash (as this workspace's recorder and `ros2 bag record`
write them) or remapped with `--topic`, pairs them exactly as the estimator node does, runs
the same estimator core as fast as it can, and writes a new rosbag2 MCAP bag with
`personality/beliefs` (not in crowd-level mode), `personality/crowd_proportions` and
`personality/grid`. Tracks may come at any rate (they are put on the model's steps). A bag
without odometry, or `--no-robot`, replays without the robot's state (a fixed camera).
Messages in another frame than `--frame-id` are skipped and counted. The estimator's
parameters come from the run's `params.yaml` beside the bag (section `estimator_node`) when
it is there, then from `--params-file`, then from `--set NAME=VALUE` (YAML values).
Exit codes: 0 written, 2 bad arguments or parameters, 3 the bag holds no usable tracks.
"""

from __future__ import annotations

import argparse
import dataclasses
import shutil
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any, Sequence

import yaml
from builtin_interfaces.msg import Time
from crowd_bags import bag
from crowd_wiring import topics
from crowd_wiring.config import replace_checked
from rclpy.serialization import serialize_message
from tqdm import tqdm

from . import conversions
from .errors import ConfigError, EstimatorError
from .estimator import EstimatorConfig, PersonalityEstimator, crowd_level_rule, scored_proportions
from .estimator_node import EstimatorNodeConfig
from .pairing import OdometryPairing

NODE_SECTION = "estimator_node"
TRACKS, ODOMETRY = topics.TRACKS, topics.ODOMETRY
NODE_ONLY = ("torch_threads", "use_sim_time", "max_clock_skew_s", "map_topic")
DEFAULT_FRAME = "map"
NO_USABLE_TRACKS_EXIT = 3
OUTPUT_TOPICS = {
    topics.BELIEFS: "crowd_msgs/msg/PersonalityBeliefArray",
    topics.PROPORTIONS: "crowd_msgs/msg/CrowdCategoryProportions",
    topics.GRID: "crowd_msgs/msg/PersonalityGrid",
}


class NoUsableTracks(EstimatorError):
    """The bag has no tracks the estimator could use (no topic, other frames, nothing scored)."""


@dataclasses.dataclass
class ReplayStats:
    """What a replay read, skipped and wrote."""

    written: dict[str, int]
    tracks_read: int = 0
    skipped: Counter[str] = dataclasses.field(default_factory=Counter)   # reason -> messages
    scored_people: int = 0
    with_robot: bool = False


def estimator_parameters(bag_path: Path, params_file: Path | None, overrides: Sequence[str]) -> dict[str, Any]:
    """The estimator node's parameters for this replay (run params, then file, then --set)."""
    values: dict[str, Any] = {}
    for path in ([bag_path.parent / "params.yaml"] if (bag_path.parent / "params.yaml").is_file() else []) + \
            ([params_file] if params_file else []):
        try:
            section = (yaml.safe_load(path.read_text()) or {}).get(NODE_SECTION, {})
        except (OSError, yaml.YAMLError) as err:
            raise ConfigError(f"--params-file: cannot read {path}: {err}") from err
        values.update((section or {}).get("ros__parameters", {}))
    for item in overrides:
        name, sep, text = item.partition("=")
        if not sep:
            raise ConfigError(f"--set: expected NAME=VALUE, got {item!r}")
        values[name.strip()] = yaml.safe_load(text)
    return values


def parse_remaps(items: Sequence[str]) -> dict[str, str]:
    """`NAME:=BAG_TOPIC` items -> {NAME: BAG_TOPIC} for the replay's two inputs."""
    remaps = {}
    for item in items:
        name, sep, target = item.partition(":=")
        name = name.strip().lstrip("/")
        if not sep or not target.strip():
            raise ConfigError(f"--topic: expected NAME:=BAG_TOPIC, got {item!r}")
        if name not in (TRACKS, ODOMETRY):
            raise ConfigError(f"--topic: {name!r} is not an input; remap {TRACKS} or {ODOMETRY}")
        remaps[name] = target.strip()
    return remaps


def resolve_topic(available: Sequence[str], wanted: str) -> str | None:
    """The bag's name for `wanted`: itself, or the same with / without the leading slash."""
    for candidate in (wanted, "/" + wanted.lstrip("/"), wanted.lstrip("/")):
        if candidate in available:
            return candidate
    return None


def replay(bag_path: Path, out_path: Path, parameters: dict[str, Any], remaps: dict[str, str] | None = None,
           use_robot: bool = True, frame_id: str | None = None, progress: bool = True) -> ReplayStats:
    """Write the beliefs bag. Raises NoUsableTracks (after writing nothing useful) when the bag
    has no tracks topic or none of its tracks could be scored."""
    parameters = dict(parameters)
    crowd_level = bool(parameters.pop("crowd_level", False))
    min_crowd_size = int(parameters.pop("min_crowd_size", EstimatorNodeConfig().min_crowd_size))
    frame_id = frame_id or str(parameters.pop("frame_id", DEFAULT_FRAME))
    parameters.pop("frame_id", None)   # given on the command line: the parameters' one is not used
    for node_only in NODE_ONLY:
        parameters.pop(node_only, None)
    config, min_crowd_size = crowd_level_rule(replace_checked(EstimatorConfig(), parameters), crowd_level, min_crowd_size)
    counts = bag.message_counts(bag_path)
    remaps = remaps or {}
    tracks_topic = resolve_topic(list(counts), remaps.get(TRACKS, TRACKS))
    if tracks_topic is None:
        raise NoUsableTracks(f"{bag_path} has no {remaps.get(TRACKS, TRACKS)!r} topic (topics: "
                             f"{', '.join(sorted(counts)) or 'none'}); remap with --topic {TRACKS}:=NAME")
    odometry_topic = resolve_topic(list(counts), remaps.get(ODOMETRY, ODOMETRY)) if use_robot else None
    estimator = PersonalityEstimator(config)
    outputs = [bag.TopicSpec(name, msgtype, bag.default_qos(msgtype)) for name, msgtype in OUTPUT_TOPICS.items()
               if not (crowd_level and name == topics.BELIEFS)]
    pairing: OdometryPairing[Any, Any] = OdometryPairing()
    stats = ReplayStats(written={}, with_robot=odometry_topic is not None)
    scored_ids: set[int] = set()
    with bag.BagWriter(out_path, outputs) as writer, \
            tqdm(total=counts[tracks_topic], desc="replay", disable=not progress) as bar:
        writer.write(topics.GRID, 0, serialize_message(
            conversions.grid_to_msg(estimator.grid, estimator.labels, f"replay of {bag_path}", Time())))

        def process(ready: list[tuple[Any, Any]]) -> None:
            for tracks, odometry in ready:
                bar.update(1)
                stamp_s = conversions.stamp_to_seconds(tracks.header.stamp)
                try:
                    reports = estimator.observe(conversions.observation_from_msgs(tracks, odometry))
                except EstimatorError as err:
                    stats.skipped["malformed"] += 1
                    print(f"replay: {tracks_topic} at {stamp_s:.3f} s skipped: {err}", file=sys.stderr)
                    continue
                for report in reports:
                    stamp = conversions.stamp_from_seconds(report.stamp_s)
                    log_ns = round(report.stamp_s * 1e9)
                    scored_ids.update(int(i) for i in report.ids[report.num_updates > 0])
                    if not crowd_level:
                        writer.write(topics.BELIEFS, log_ns,
                                     serialize_message(conversions.beliefs_to_msg(report, stamp)))
                    writer.write(topics.PROPORTIONS, log_ns, serialize_message(
                        conversions.proportions_to_msg(*scored_proportions(report, estimator.grid, min_crowd_size),
                                                       stamp)))

        inputs = [tracks_topic] + ([odometry_topic] if odometry_topic else [])
        msg: Any   # rosbags' decoded messages: read by attribute, as conversions reads rclpy's
        for topic, _, msg in bag.read_messages(bag_path, inputs):
            problem = conversions.check_header(msg.header, frame_id, 0.0, 0.0)
            if problem:
                stats.skipped[f"{topic} {problem}"] += 1
                continue
            stamp_s = conversions.stamp_to_seconds(msg.header.stamp)
            if topic == tracks_topic:
                stats.tracks_read += 1
                process(pairing.add_tracks(stamp_s, msg))
            else:
                process(pairing.add_odometry(stamp_s, msg))
        process(pairing.drain())
        stats.written = dict(writer.counts)
    stats.scored_people = len(scored_ids)
    if stats.scored_people == 0:
        shutil.rmtree(out_path)   # a bag of uniform beliefs would pass for a result
        skipped = "; ".join(f"{reason}: {n}" for reason, n in stats.skipped.items()) or "nothing skipped"
        raise NoUsableTracks(f"no person in {tracks_topic} of {bag_path} could be scored, nothing written "
                             f"({stats.tracks_read} messages used; {skipped})")
    return stats


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="replay", description=__doc__.splitlines()[0])
    parser.add_argument("bag", type=Path, help="recorded bag directory (metadata.yaml + .mcap)")
    parser.add_argument("--out", type=Path, required=True, help="new bag directory to write (must not exist)")
    parser.add_argument("--params-file", type=Path, help="ROS parameters file with an estimator_node section")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="override one estimator parameter")
    parser.add_argument("--topic", action="append", default=[], metavar="NAME:=BAG_TOPIC",
                        help=f"read input NAME ({TRACKS} or {ODOMETRY}) from BAG_TOPIC")
    parser.add_argument("--no-robot", action="store_true", help="ignore the robot's odometry (a fixed camera)")
    parser.add_argument("--frame-id", help=f"frame the inputs must be in (default: the parameters' frame_id, else {DEFAULT_FRAME})")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    try:
        stats = replay(args.bag, args.out, estimator_parameters(args.bag, args.params_file, args.set),
                       parse_remaps(args.topic), use_robot=not args.no_robot, frame_id=args.frame_id,
                       progress=not args.no_progress)
    except NoUsableTracks as err:
        print(f"replay: {err}", file=sys.stderr)
        return NO_USABLE_TRACKS_EXIT
    except (EstimatorError, ValueError) as err:
        print(f"replay: {err}", file=sys.stderr)
        return 2
    elapsed = time.perf_counter() - start
    skipped = sum(stats.skipped.values())
    print(f"replay: wrote {args.out} in {elapsed:.1f} s: {stats.scored_people} people scored from "
          f"{stats.tracks_read} tracks messages ({'with' if stats.with_robot else 'without'} the robot"
          f"{f', {skipped} skipped' if skipped else ''}); " + ", ".join(f"{k} {v}" for k, v in stats.written.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
