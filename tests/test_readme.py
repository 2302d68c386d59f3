"""The README stays true: its two commands exist, and every node parameter is documented."""

import dataclasses
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text()


def node_configs():
    from active_planner.comfort import ComfortConfig
    from crowd_adapters.core import (HunavAdapterConfig, LegTrackerAdapterConfig, PeopleAdapterConfig,
                                     SpencerAdapterConfig)
    from active_planner.coverage import CoverageConfig
    from active_planner.drive import DriveConfig
    from active_planner.goals import GoalConfig
    from active_planner.patrol import PatrolConfig
    from active_planner.patrol_node import PatrolNodeConfig
    from active_planner.planner_io import CostConfig, PlannerConfig
    from active_planner.planner_node_config import PlannerNodeConfig
    from active_planner.rollout import RolloutConfig
    from active_planner.seek import SeekConfig
    from crowd_sim_node.sim_node import SimNodeConfig
    from crowd_sim_node.simulation import SimConfig
    from personality_estimator.estimator import EstimatorConfig
    from personality_estimator.estimator_node import EstimatorNodeConfig
    from crowd_study.game import GameConfig
    from crowd_study.game_node import GameNodeConfig
    return [SimNodeConfig, SimConfig, EstimatorNodeConfig, EstimatorConfig, PatrolNodeConfig, PatrolConfig,
            PlannerNodeConfig, PlannerConfig, CostConfig, RolloutConfig, ComfortConfig, CoverageConfig, GoalConfig,
            DriveConfig, SeekConfig, SpencerAdapterConfig, HunavAdapterConfig, LegTrackerAdapterConfig, PeopleAdapterConfig,
            GameNodeConfig, GameConfig]


@pytest.mark.ros
def test_every_node_parameter_is_in_the_readme():
    missing = [f"{cls.__name__}.{f.name}" for cls in node_configs() for f in dataclasses.fields(cls)
               if f"`{f.name}`" not in README]
    assert not missing, f"parameters missing from README.md: {missing}"


def test_the_quick_start_commands_are_make_targets():
    makefile = (REPO / "Makefile").read_text()
    for target in re.findall(r"^make (\w+)", README, flags=re.MULTILINE):
        assert re.search(rf"^{target}:", makefile, flags=re.MULTILINE), f"make {target} is not a Makefile target"
    assert "make run" in README and "make test" in README
    assert "make test" in (REPO / ".ci" / "run").read_text()
