"""One home for the graph's wiring: every node takes its topic names and QoS profiles from
crowd_wiring.topics, and every topic a run records is one of its names."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
import yaml

from crowd_tools import experiment_plan
from crowd_wiring import topics

REPO = Path(__file__).resolve().parents[1]
SOURCES = sorted(p for p in REPO.glob("src/*/*/*.py") if p.name != "topics.py")
NAMES = {value for name, value in vars(topics).items() if name.isupper() and isinstance(value, str)}


def _calls(path: Path, names: set[str]) -> list[ast.Call]:
    return [node for node in ast.walk(ast.parse(path.read_text(), str(path))) if isinstance(node, ast.Call)
            and getattr(node.func, "attr", getattr(node.func, "id", None)) in names]


def test_no_node_spells_a_topic_of_the_graph():
    spelled = [f"{path.relative_to(REPO)}:{call.lineno}" for path in SOURCES
               for call in _calls(path, {"create_publisher", "create_subscription", "create_service"})
               if len(call.args) > 1 and isinstance(call.args[1], ast.Constant) and call.args[1].value in NAMES]
    assert not spelled, f"topic names spelled out instead of taken from crowd_wiring.topics: {spelled}"


def test_no_module_builds_its_own_qos_profile():
    built = [f"{path.relative_to(REPO)}:{call.lineno}" for path in SOURCES for call in _calls(path, {"QoSProfile"})]
    assert not built, f"QoS profiles built outside crowd_wiring.topics: {built}"


@pytest.mark.parametrize("config", sorted(REPO.glob("config/*.yaml")))
def test_every_recorded_topic_is_a_topic_of_the_graph(config: Path):
    record = yaml.safe_load(config.read_text()).get("run", {}).get("record", [])
    unknown = sorted({spec.split(":")[0] for spec in record} - NAMES)
    assert not unknown, f"{config.name} records topics crowd_wiring.topics does not name: {unknown}"


def test_the_experiments_record_topics_of_the_graph():
    assert {spec.split(":")[0] for spec in experiment_plan.RECORD} <= NAMES


@pytest.mark.ros
def test_profiles():
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    latched = topics.profile(topics.Qos.LATCHED)
    assert (latched.depth, latched.durability) == (1, DurabilityPolicy.TRANSIENT_LOCAL)
    assert topics.profile(topics.Qos.SENSOR).reliability == ReliabilityPolicy.BEST_EFFORT
    assert topics.profile(topics.Qos.SENSOR, depth=100).reliability == ReliabilityPolicy.BEST_EFFORT
    assert topics.profile(topics.Qos.STATE).reliability == ReliabilityPolicy.RELIABLE
    assert [topics.profile(q).depth for q in (topics.Qos.STATE, topics.Qos.LATEST, topics.Qos.LOCKSTEP)] == [10, 1, 1000]
    assert topics.profile(topics.Qos.LATCHED, depth=100).depth == 100
