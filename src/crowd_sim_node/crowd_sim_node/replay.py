"""Replay a recorded bag's tracked agents through the personality estimator, offline.

    python -m crowd_sim_node.replay bags/<run>/bag --out bags/<run>/replay [--set likelihood=cosine]

Reads `tracked_agents` and `robot/odom` from the bag (nothing else), pairs them exactly as
the estimator node does, runs the same estimator core as fast as it can, and writes a new
rosbag2 MCAP bag with `personality/beliefs` (not in crowd-level mode),
`personality/crowd_proportions` and `personality/grid`. The estimator's parameters come
from the run's `params.yaml` beside the bag (section `estimator_node`) when it is there,
then from `--params-file`, then from `--set NAME=VALUE` (YAML values).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import yaml
from builtin_interfaces.msg import Time
from personality_estimator import conversions
from personality_estimator.config import replace_checked
from personality_estimator.errors import EstimatorError
from personality_estimator.estimator import EstimatorConfig, PersonalityEstimator, crowd_proportions
from personality_estimator.pairing import OdometryPairing
from rclpy.serialization import serialize_message
from tqdm import tqdm

from . import bag
from .errors import CrowdSimError

NODE_SECTION = "estimator_node"
OUTPUT_TOPICS = {
    "personality/beliefs": "crowd_msgs/msg/PersonalityBeliefArray",
    "personality/crowd_proportions": "crowd_msgs/msg/CrowdCategoryProportions",
    "personality/grid": "crowd_msgs/msg/PersonalityGrid",
}


def estimator_parameters(bag_path: Path, params_file: Path | None, overrides: Sequence[str]) -> dict[str, Any]:
    """The estimator node's parameters for this replay (run params, then file, then --set)."""
    values: dict[str, Any] = {}
    for path in ([bag_path.parent / "params.yaml"] if (bag_path.parent / "params.yaml").is_file() else []) + \
            ([params_file] if params_file else []):
        try:
            section = (yaml.safe_load(path.read_text()) or {}).get(NODE_SECTION, {})
        except (OSError, yaml.YAMLError) as err:
            raise CrowdSimError(f"--params-file: cannot read {path}: {err}") from err
        values.update((section or {}).get("ros__parameters", {}))
    for item in overrides:
        name, sep, text = item.partition("=")
        if not sep:
            raise CrowdSimError(f"--set: expected NAME=VALUE, got {item!r}")
        values[name.strip()] = yaml.safe_load(text)
    return values


def replay(bag_path: Path, out_path: Path, parameters: dict[str, Any], progress: bool = True) -> dict[str, int]:
    """Write the beliefs bag; returns the messages written per topic."""
    crowd_level = bool(parameters.pop("crowd_level", False))
    for node_only in ("frame_id", "torch_threads", "use_sim_time"):
        parameters.pop(node_only, None)
    config = replace_checked(EstimatorConfig(), parameters)
    if crowd_level:
        config = dataclasses.replace(config, grid="categories")
    estimator = PersonalityEstimator(config)
    topics = [bag.TopicSpec(name, msgtype, bag.default_qos(msgtype)) for name, msgtype in OUTPUT_TOPICS.items()
              if not (crowd_level and name == "personality/beliefs")]
    pairing: OdometryPairing[Any, Any] = OdometryPairing()
    counts = bag.message_counts(bag_path)
    total = counts.get("tracked_agents", 0)
    with bag.BagWriter(out_path, topics) as writer, tqdm(total=total, desc="replay", disable=not progress) as bar:
        grid = conversions.grid_to_msg(estimator.grid, estimator.labels, f"replay of {bag_path}", Time())
        writer.write("personality/grid", 0, serialize_message(grid))

        def process(ready: list[tuple[Any, Any]]) -> None:
            for tracks, odometry in ready:
                bar.update(1)
                stamp = Time(sec=tracks.header.stamp.sec, nanosec=tracks.header.stamp.nanosec)
                log_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
                try:
                    report = estimator.update(conversions.observation_from_msgs(tracks, odometry))
                except EstimatorError as err:
                    print(f"replay: tracked_agents at {log_ns * 1e-9:.3f} s skipped: {err}", file=sys.stderr)
                    continue
                if not crowd_level:
                    writer.write("personality/beliefs", log_ns, serialize_message(conversions.beliefs_to_msg(report, stamp)))
                shares = crowd_proportions(report.probabilities, estimator.grid)
                writer.write("personality/crowd_proportions", log_ns,
                             serialize_message(conversions.proportions_to_msg(shares, len(report.ids), stamp)))

        for topic, _, msg in bag.read_messages(bag_path, ["tracked_agents", "robot/odom"]):
            stamp_s = conversions.stamp_to_seconds(msg.header.stamp)
            process(pairing.add_tracks(stamp_s, msg) if topic == "tracked_agents" else pairing.add_odometry(stamp_s, msg))
        process(pairing.drain())
        return writer.counts


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m crowd_sim_node.replay", description=__doc__.splitlines()[0])
    parser.add_argument("bag", type=Path, help="recorded bag directory (metadata.yaml + .mcap)")
    parser.add_argument("--out", type=Path, required=True, help="new bag directory to write (must not exist)")
    parser.add_argument("--params-file", type=Path, help="ROS parameters file with an estimator_node section")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="override one estimator parameter")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    try:
        counts = replay(args.bag, args.out, estimator_parameters(args.bag, args.params_file, args.set),
                        progress=not args.no_progress)
    except (CrowdSimError, EstimatorError, ValueError) as err:
        print(f"replay: {err}", file=sys.stderr)
        return 2
    elapsed = time.perf_counter() - start
    print(f"replay: wrote {args.out} in {elapsed:.1f} s: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
