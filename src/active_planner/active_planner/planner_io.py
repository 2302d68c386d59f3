"""What the planner takes and gives (ROS-free): its configs (PlannerConfig, CostConfig, whose
field names double as the planner node's ROS parameters), one observation, one step's result,
and the conversions around them (the nearest people kept, the body-frame command).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from crowd_wiring.config import param
from personality_estimator.geometry import nearest_rows
from personality_estimator.scenarios import Scenario
from personality_estimator.units import BODY_RADIUS_M, COLLISION_DISTANCE_M, D_SAFE_M, DT_S, T_R, paper_sq_to_m2

from .bezier import BRAKE_ROW, STRAIGHT_ROW, WARM_START_ROW
from .costs import CollisionCost, CostTerm, CoverageCost, GoalCost, InformationGainCost, WallCost
from .errors import PlannerError, require_positive

MODES = ("active", "inactive", "comfort")
FIXED_ROWS = (WARM_START_ROW, STRAIGHT_ROW, BRAKE_ROW)   # always finalists
SELECTIONS = ("argmin", "mppi")
PER_PAPER_AREA = 1.0 / paper_sq_to_m2(1.0)   # 1 / pu^2 in 1 / m^2: converts the paper's alphas


@dataclass(frozen=True)
class PlannerConfig:
    """Sampling, selection and mode (field names double as planner-node ROS parameters)."""

    mode: str = param("active", "active (w_active), inactive (w_active = 0) or comfort (w_active adapted near the user)")
    num_samples: int = param(64, "K, candidate curves per step (3 of them fixed: warm start, straight, brake)")
    finalists: int = param(16, "K_f, candidates that get the learned-crowd rollout (the fixed three, then the lowest model-free costs, then the lowest bounds); 0 = all K")
    finalists_by_bound: float = param(0.5, "share of the free finalist places filled by the lowest bound (model-free cost less the entropy of every human in reach) instead of the model-free cost")
    horizon_steps: int = param(T_R, "T_R, planning horizon in steps of dt")
    bezier_degree: int = param(3, "degree n of the candidate Bezier curves")
    sample_spread: float = param(0.5, "std of the sampled control points about the straight line, as a fraction of the reach")
    max_speed_mps: float = param(1.5, "robot speed limit of every candidate step and of the command (m/s)")
    seed: int = param(0, "seed of the candidate sampler")
    selection: str = param("argmin", "argmin (the lowest-cost curve, the paper's) or mppi (exp(-C/temperature)-weighted average, re-scored and commanded only when its collision and wall costs are no higher than the best curve's)")
    temperature: float = param(0.1, "MPPI temperature lambda (cost units)")
    final_filter: bool = param(True, "pass the first action through NN_f with the robot's rays (the paper's last step)")
    carrot_lookahead_m: float = param(2.5, "the goal g is the point this far ahead along the waypoint loop (m)")
    waypoint_tolerance_m: float = param(0.8, "a waypoint counts as passed within this distance (m)")
    yaw_gain: float = param(2.0, "yaw rate (rad/s) per radian between the robot's yaw and its direction of motion")
    max_yaw_rate_rps: float = param(2.0, "yaw-rate limit (rad/s)")
    max_gap_s: float = param(1.5 * DT_S, "a track unseen longer than this restarts its history (s)")
    human_reach_mps: float = param(2.2, "the fastest a person may step toward the robot (m/s; the top preferred speed of the paper's personalities): the command never closes in on anyone so far that one such step could complete a contact")
    evade_within_s: float = param(0.5, "a person whose straight course meets the robot's within this time makes the robot step aside: the command becomes the velocity nearest to it that keeps clear of everyone on their straight courses for twice as long, inside the free space (s; holonomic drive); 0 = off")
    evade_turn_rad: float = param(math.pi / 3, "the evasive step also follows each person on their velocity turned by -/+ this angle (rad; 2 sigma of the paper's heading noise pi/6): a walker may turn that sharply within a step; 0 = straight on only")

    def validate(self) -> None:
        if self.mode not in MODES:
            raise PlannerError(f"mode: {self.mode!r} is not one of {', '.join(MODES)}")
        if self.selection not in SELECTIONS:
            raise PlannerError(f"selection: {self.selection!r} is not one of {', '.join(SELECTIONS)}")
        if not 0.0 <= self.finalists_by_bound <= 1.0:
            raise PlannerError(f"finalists_by_bound: must be in [0, 1], got {self.finalists_by_bound}")
        if not (self.finalists == 0 or self.finalists >= len(FIXED_ROWS)):
            raise PlannerError(f"finalists: must be 0 (all candidates) or >= {len(FIXED_ROWS)}, got {self.finalists}")
        require_positive(self, ("sample_spread", "max_speed_mps", "temperature", "carrot_lookahead_m", "waypoint_tolerance_m",
                     "yaw_gain", "max_yaw_rate_rps", "max_gap_s"))
        if not 0.0 <= self.evade_turn_rad < math.pi:   # NaN fails too
            raise PlannerError(f"evade_turn_rad: must be in [0, pi), got {self.evade_turn_rad}")
        for name in ("human_reach_mps", "evade_within_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise PlannerError(f"{name}: must be finite and >= 0, got {value}")


@dataclass(frozen=True)
class CostConfig:
    """Cost weights and constants (see the table in `costs`)."""

    w_goal: float = param(0.0005, "weight of C_goal (the paper's)")
    alpha_goal_per_m2: float = param(0.003 * PER_PAPER_AREA, "alpha_goal (1/m^2): the paper's 0.003 / pu^2")
    w_coll: float = param(10.0, "weight of C_coll, per (human, step) at contact")
    collision_constant_velocity: bool = param(True, "C_coll takes per human and step the nearer of the model's and the constant-velocity prediction (a guard against model error)")
    alpha_coll_per_m2: float = param(0.1 * PER_PAPER_AREA, "alpha_coll (1/m^2): the paper's 0.1 / pu^2")
    collision_margin_growth_mps: float = param(0.1, "C_coll counts a predicted distance t steps ahead as this much (m/s) times t dt nearer: room for the prediction's error, which grows with the look-ahead")
    collision_penetration_gain: float = param(4.0, "C_coll per (human, step) rises by this much more from contact to full overlap, so driving through a person never looks cheaper than stopping at its edge")
    safe_distance_m: float = param(D_SAFE_M, "d_safe: C_coll is 0 beyond this centre distance (m)")
    contact_distance_m: float = param(COLLISION_DISTANCE_M, "C_coll is at its maximum from this centre distance in (m)")
    w_active: float = param(1.0, "weight of C_active in active mode (per nat); its base in comfort mode")
    w_walls: float = param(10.0, "cost per step the robot spends closer than wall_margin_m to a wall")
    wall_margin_m: float = param(BODY_RADIUS_M, "wall clearance of the robot's centre (m)")

    def terms(self, scenario: Scenario) -> list[CostTerm]:
        return [
            GoalCost(self.w_goal, self.alpha_goal_per_m2),
            CollisionCost(self.w_coll, self.alpha_coll_per_m2, self.safe_distance_m, self.contact_distance_m,
                          self.collision_constant_velocity, self.collision_margin_growth_mps,
                          self.collision_penetration_gain),
            InformationGainCost(self.w_active),
            WallCost(self.w_walls, self.wall_margin_m, scenario.contains),
            CoverageCost(0.0),   # weight set per step: w_active (of the mode) * w_coverage
        ]


@dataclass(frozen=True)
class PlannerObservation:
    """One instant as the planner's inputs give it (map frame, SI)."""

    stamp_s: float
    robot_position: np.ndarray   # (2,) m
    robot_velocity: np.ndarray   # (2,) m/s
    robot_yaw: float             # rad
    ids: np.ndarray              # (N,) track ids
    positions: np.ndarray        # (N, 2) m
    velocities: np.ndarray       # (N, 2) m/s
    log_beliefs: np.ndarray      # (N, M) natural-log beliefs, row for row with ids
    robot_yaw_rate_rps: float = 0.0   # rad/s (a differential base's rollout starts from it)


@dataclass(frozen=True)
class PlanResult:
    """Everything one planning step decided (the node publishes it)."""

    stamp_s: float
    command_mps: np.ndarray            # (2,) map-frame velocity to command (after NN_f and the guards)
    body_velocity_mps: np.ndarray      # (2,) the command in the body frame (differential: (v, 0))
    yaw_rate_rps: float                # the command's yaw rate
    first_action_mps: np.ndarray       # (2,) the chosen curve's first step
    best_index: int                    # argmin row (-1: the MPPI average, commanded when it costs no more than that row)
    best_control_points: np.ndarray    # (n+1, 2)
    best_path: np.ndarray              # (T+1, 2)
    goal: np.ndarray                   # (2,) the carrot
    costs: dict[str, float]            # the chosen curve's weighted cost per term
    total_cost: float
    candidate_paths: np.ndarray        # (K, T+1, 2)
    candidate_costs: np.ndarray        # (K,) totals
    w_active: float
    num_humans: int
    num_affected: int                  # humans predicted in at least one candidate's own world
    steps_done: int                    # rollout steps (T unless over budget)
    over_budget: bool
    timings_s: dict[str, float] = field(default_factory=dict)
    sought_id: int = -1                # the track the carrot was moved to (`seek`), -1 for the goal's own
    exploring: bool = False            # the carrot was moved to the coverage map's best cell to look at (`seek_explore`)
    evaded: bool = False               # a person's straight course met the robot's soon: the command stepped aside (`evade_within_s`)


def nearest_people(obs: PlannerObservation, max_agents: int) -> tuple[PlannerObservation, int]:
    """`obs` with at most `max_agents` people, the nearest to the robot, and how many were dropped."""
    excess = len(obs.ids) - max_agents
    if excess <= 0:
        return obs, 0
    keep = nearest_rows(obs.positions, obs.robot_position, max_agents)
    return replace(obs, ids=np.asarray(obs.ids)[keep], positions=np.asarray(obs.positions)[keep],
                   velocities=np.asarray(obs.velocities)[keep], log_beliefs=np.asarray(obs.log_beliefs)[keep]), excess


def body_command(velocity: np.ndarray, yaw: float, config: PlannerConfig) -> tuple[np.ndarray, float]:
    """Body-frame linear velocity (2,) and a yaw rate that turns the robot toward its motion."""
    c, s = math.cos(yaw), math.sin(yaw)
    body = np.array([c * velocity[0] + s * velocity[1], -s * velocity[0] + c * velocity[1]])
    if np.linalg.norm(velocity) < 0.05:
        return body, 0.0
    error = math.atan2(velocity[1], velocity[0]) - yaw
    error = math.atan2(math.sin(error), math.cos(error))
    return body, float(np.clip(config.yaw_gain * error, -config.max_yaw_rate_rps, config.max_yaw_rate_rps))
