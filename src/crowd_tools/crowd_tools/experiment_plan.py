"""What a sweep runs: the presets, the controllers, the runs of each experiment and their
resolved orchestrator configs (experiments.py runs them)."""

from __future__ import annotations

import importlib.util
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from crowd_wiring import topics

from . import orchestrate, orchestrate_config
from .errors import CrowdToolsError

REPO = Path(__file__).resolve().parents[3]
MODES = ('active', 'inactive')
NOISE_LEVELS_RAD = (0.0, math.pi / 6, math.pi / 3, math.pi / 2)
PAPER_NOISE_RAD = math.pi / 6
THREE_CATEGORIES = 'aggressive=0.33,normal=0.33,shy=0.34'
RECORDER, SIM, ESTIMATOR = 'recorder', 'sim_node', 'estimator_node'
GRAPH_CONTROLLER = 'planner_node'   # default.yaml's controller, replaced by the run's own
RECORD = (
    f'{topics.CLOCK}:rosgraph_msgs/msg/Clock',
    f'{topics.ODOMETRY}:nav_msgs/msg/Odometry',
    f'{topics.TRACKS}:crowd_msgs/msg/TrackedAgentArray',
    f'{topics.GROUND_TRUTH}:crowd_msgs/msg/CrowdGroundTruth',
    f'{topics.CMD_VEL}:geometry_msgs/msg/Twist',
    f'{topics.DIAGNOSTICS}:crowd_msgs/msg/PlannerDiagnostics',
    f'{topics.BELIEFS}:crowd_msgs/msg/PersonalityBeliefArray',
    f'{topics.PROPORTIONS}:crowd_msgs/msg/CrowdCategoryProportions',
    f'{topics.GRID}:crowd_msgs/msg/PersonalityGrid',
)


class ExperimentError(CrowdToolsError):
    """A bad preset, controller or option; the message names it."""


# Whether the likelihood widens near the robot (the estimator's and the planner's
# robot_distance_bands), by what the simulated humans are. The bands are calibrated on ORCA people,
# whose reactions to a close robot the model predicts 2-3 times worse; learned-model humans react
# by the model itself, and their errors do not grow near the robot (error_by_distance.json: ratios
# 0.75-1.31 of the far band's), so there the bands would only discount good evidence.
DISTANCE_BANDS_BY_MOTION_MODEL = {'learned': False, 'orca': True}


def distance_bands_for(motion_model: str) -> bool:
    """robot_distance_bands for humans moved by ``motion_model`` (learned or orca)."""
    if motion_model not in DISTANCE_BANDS_BY_MOTION_MODEL:
        msg = f'motion model {motion_model!r} is not one of {", ".join(DISTANCE_BANDS_BY_MOTION_MODEL)}'
        raise ExperimentError(msg)
    return DISTANCE_BANDS_BY_MOTION_MODEL[motion_model]


@dataclass(frozen=True)
class Preset:
    """How much of the paper's experiments one command runs."""

    name: str
    steps: int                        # simulation steps of every run
    seeds: tuple[int, ...]            # of the grid (the same for both modes)
    grid_humans: tuple[int, ...]
    side_humans: int                  # N of the noise sweep, ring3x and mismatch runs
    side_seeds: tuple[int, ...]       # seeds of those runs
    crowd_humans: int                 # N of the 33/33/34 crowd (categories, privacy)
    timeout_s: float                  # wall-clock limit of one run's stepping
    # Lock-step waits this long for the controller's command and the estimator's output before
    # stepping anyway: a stall guard only, well above one planning step at the preset's largest N.
    lockstep_timeout_s: float
    scenarios: tuple[str, ...] = ('ring', 'room')


PRESETS = {
    # quick: long and paired enough to show the active robot's effect (600 steps and 3 seeds gave
    # intervals spanning 0 on every cell; 1,000 steps and 5-10 seeds excluded 0 in-process), and
    # about 50 minutes of 2 cores
    'quick': Preset('quick', steps=1000, seeds=(0, 1, 2, 3, 4), grid_humans=(5, 10), side_humans=10,
                    side_seeds=(0,), crowd_humans=30, timeout_s=600.0, lockstep_timeout_s=10.0),
    'full': Preset('full', steps=2000, seeds=(0, 1, 2), grid_humans=(1, 5, 10, 30, 100), side_humans=30,
                   side_seeds=(0, 1, 2), crowd_humans=100, timeout_s=7200.0,
                   lockstep_timeout_s=60.0),
}


@dataclass(frozen=True)
class Controller:
    """The node that drives the robot: its ROS name, module, and whether it takes ``mode``."""

    name: str
    module: str
    takes_mode: bool


CONTROLLERS = {
    'planner': Controller('planner_node', 'active_planner.planner_node', True),
    'patrol': Controller('patrol_node', 'active_planner.patrol_node', False),
}


def resolve_controller(choice: str) -> Controller:
    """The controller for ``choice`` (auto: the planner node when it is installed, else patrol)."""
    if choice == 'auto':
        return CONTROLLERS['planner' if importlib.util.find_spec(CONTROLLERS['planner'].module) else 'patrol']
    if choice not in CONTROLLERS:
        msg = f'--controller: {choice!r} is not one of auto, {", ".join(CONTROLLERS)}'
        raise ExperimentError(msg)
    return CONTROLLERS[choice]


@dataclass(frozen=True)
class RunSpec:
    """One run of one experiment."""

    experiment: str
    scenario: str
    humans: int
    mode: str
    seed: int
    steps: int
    crowd: str = 'random'
    motion_model: str = 'learned'
    heading_noise_rad: float = PAPER_NOISE_RAD
    crowd_level: bool = False

    @property
    def name(self) -> str:
        """Unique within a preset; the noise level appears in the noise sweep's names."""
        noise = f'-sigma{round(math.degrees(self.heading_noise_rad))}' if self.experiment == 'noise' else ''
        return f'{self.experiment}-{self.scenario}-n{self.humans}-{self.mode}{noise}-s{self.seed}'

    @property
    def cell(self) -> tuple[str, str, int, float]:
        """What the seeds of one table cell share (mode aside)."""
        return self.experiment, self.scenario, self.humans, self.heading_noise_rad


def plan_runs(preset: Preset) -> list[RunSpec]:
    """Every run of a preset, grid first."""
    steps = preset.steps
    runs = [RunSpec('grid', scenario, humans, mode, seed, steps)
            for scenario in preset.scenarios for humans in preset.grid_humans
            for mode in MODES for seed in preset.seeds]
    side = preset.side_humans
    for seed in preset.side_seeds:
        runs += [RunSpec('noise', 'ring', side, 'active', seed, steps, heading_noise_rad=sigma)
                 for sigma in NOISE_LEVELS_RAD]
        runs += [RunSpec('ring3x', 'ring3x', side, mode, seed, steps) for mode in MODES]
        runs.append(RunSpec('mismatch', 'ring', side, 'active', seed, steps, crowd=THREE_CATEGORIES,
                            motion_model='orca'))
    runs.append(RunSpec('categories', 'room', preset.crowd_humans, 'active', preset.seeds[0], steps,
                        crowd=THREE_CATEGORIES))
    runs.append(RunSpec('privacy', 'room', preset.crowd_humans, 'active', preset.seeds[0], steps,
                        crowd=THREE_CATEGORIES, crowd_level=True))
    return runs


def run_config(spec: RunSpec, controller: Controller, preset: Preset, sets: Sequence[str] = ()) -> dict[str, Any]:
    """The orchestrator config of one run: an overlay of config/default.yaml, the one graph
    definition (``sets``: NODE.PARAM=VALUE overrides)."""
    record = [t for t in RECORD if not (spec.crowd_level and t.startswith(f'{topics.BELIEFS}:'))]
    # The estimator runs on sim time (default.yaml): it stamps its grid with its clock, and the
    # recorder logs unstamped messages at the latest stamp seen, so a wall-clock stamp would skew
    # the bag. The controller stays on wall time: its input-wait timer must tick while lock-step
    # holds the sim clock still (it stamps its outputs with the odometry's stamp).
    bands = distance_bands_for(spec.motion_model)
    control: dict[str, Any] = {'scenario': spec.scenario}
    if controller.takes_mode:   # the planner: its information term scores as the estimator does
        # and its wait for a stamp's beliefs is a stall guard too, as the sim's wait for the command
        # (at the node's 0.5 s a busy host made 1-2 steps per run plan without them), half of it so
        # that the plan still meets the sim's wait
        control.update(seed=spec.seed, mode=spec.mode, robot_distance_bands=bands,
                       beliefs_wait_s=preset.lockstep_timeout_s / 2)
    base = orchestrate_config.load_config(orchestrate.REPO_CONFIG)
    nodes = [node for node in base['run']['nodes'] if node['name'] != GRAPH_CONTROLLER]
    changes: dict[str, Any] = {
        'run': {
            'name': spec.name, 'steps': spec.steps, 'seed': spec.seed, 'scenario': spec.scenario,
            'humans': spec.humans, 'timeout_s': preset.timeout_s, 'record': record,
            'nodes': [*nodes, {'name': controller.name, 'module': controller.module}],
        },
        SIM: {orchestrate_config.PARAMS_KEY: {
            'lockstep_timeout_s': preset.lockstep_timeout_s, 'crowd': spec.crowd, 'motion_model': spec.motion_model,
            'heading_noise_rad': spec.heading_noise_rad}},
        # the estimator's wait for a stamp's odometry too: past it the tracks go with an earlier one
        ESTIMATOR: {orchestrate_config.PARAMS_KEY: {'scenario': spec.scenario, 'crowd_level': spec.crowd_level,
                                                     'robot_distance_bands': bands,
                                                     'odometry_wait_s': preset.lockstep_timeout_s / 2}},
        GRAPH_CONTROLLER: None,
        controller.name: {orchestrate_config.PARAMS_KEY: control},
    }
    try:
        out = orchestrate_config.apply_overrides(orchestrate_config.overlay(base, changes), {}, sets)
        orchestrate_config.parse_config(out)
    except orchestrate_config.OrchestrationError as err:
        msg = f'--set: {err}'
        raise ExperimentError(msg) from err
    plain: dict[str, Any] = _plain(out)
    return plain


def _plain(value: Any) -> Any:
    """``value`` as run.yaml gives it back (a YAML round trip: tuples become lists)."""
    return yaml.safe_load(yaml.safe_dump(value, sort_keys=False))
