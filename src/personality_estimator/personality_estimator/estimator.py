"""The personality estimator core (ROS-free): tracked people in, per-person beliefs out.

At each update the estimator scores every tracked person's observed velocity against the
predictions it made at the previous update for each of the M personalities, folds the
scores into that person's belief, then predicts the next velocity of every person for all
M personalities in one batched pass (the phi-free encoder runs once per person; only the
small phi head and NN_f run M times). Inputs are only what a tracker and the robot's map
give: positions, velocities, the robot's own state and the walls; headings are estimated
from each track, and only people the robot sees enter anyone's neighbourhood.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from . import belief, personality
from .belief import MIN_LOG_PROB, BeliefConfig
from crowd_wiring.config import param
from .errors import ConfigError, EstimatorError
from .features import MIN_FACING_SPEED_MPS, Features, build_features, estimate_heading, facing_yaw, to_world
from .geometry import Walls, cast_rays, nearest_rows
from .goal_headings import GoalHeadingBeliefs, GoalHeadingConfig, expand_headings
from .likelihood import LIKELIHOOD_SCALES, RobotDistanceBands, banded_log_likelihood
from .model import BehaviourModel, load_model, personality_space_of
from .observation import Observation, check_observation
from .resample import TickResampler
from .tracks import TrackBeliefs, TrackConfig
from .units import BODY_RADIUS_M, D_H_M, DT_S, NUM_RAYS, T_H

TICK_GAP_S = 1.5 * DT_S   # a prediction scores the next model step only
SHIPPED_MODEL = Path(__file__).resolve().parent / "models" / "behaviour.pt"
# Trained on crowds that walk as real pedestrians do (personality space 'walkers', people who stop):
# for recorded scenes and real trackers. models/walkers.md says how it was made.
WALKERS_MODEL = SHIPPED_MODEL.with_name("walkers.pt")
SHIPPED_MODELS = {"": SHIPPED_MODEL, "walkers": WALKERS_MODEL}
LIKELIHOODS = tuple(LIKELIHOOD_SCALES)
GRIDS = ("prior", "categories")


@dataclass(frozen=True)
class EstimatorConfig:
    """Estimator settings; field names double as the estimator node's ROS parameters."""

    grid: str = param("prior", "representative personalities: 'prior' (k-means of the prior, M of them) or 'categories' (aggressive, normal, shy)")
    num_personalities: int = param(27, "M, the size of the 'prior' grid (27 = a 3x3x3-sized quantisation)")
    grid_seed: int = param(0, "seed of the 'prior' grid's k-means")
    likelihood: str = param("robust", "'robust' (heavy-tailed speed term + heading term), 'speed_heading' (Gaussian speed term + heading term), 'gaussian' (on the velocity error) or 'cosine' (the paper's, heading only)")
    sigma_mps: float = param(0.0, "scale of the speed term (robust, speed_heading) or of the velocity error (gaussian), m/s; 0 = calibrated in the model file")
    alpha: float = param(0.0, "sharpness of the heading term (robust, speed_heading, cosine); 0 = calibrated in the model file")
    error_correlation_steps: float = param(0.0, "robust: the model steps over which a person's errors stay correlated (their speed term counts 1 / this per step); 0 = calibrated in the model file")
    robot_distance_bands: bool = param(True, "widen the likelihood's scales for a person near the robot by the model file's calibrated bands (the model predicts reactions to a close robot less well); false = one set of scales at every distance (the paper's)")
    forgetting: float = param(0.0, "mix each belief toward uniform by this fraction before an update (0 = static personality)")
    min_log_prob: float = param(MIN_LOG_PROB, "floor of every log-probability after an update: keeps each personality reachable; a higher floor forgets the evidence beyond it")
    forget_after_s: float = param(60.0, "drop a track unseen for this long (s): a tracker reuses ids, and a reused id must not inherit a stranger's belief; 0 = keep every belief forever (a simulator's ids)")
    max_agents: int = param(200, "people per message beyond this, farthest from the robot first, are dropped and counted (bounds the step time)")
    max_gap_s: float = param(1.0, "two samples of a track at most this far apart (s) are interpolated onto the model's steps; a longer gap restarts the track's history")
    scenario: str = param("room", "the built-in world whose walls the rays are cast in: room, ring, ring3x, or open (no walls)")
    map_yaml: str = param("", "a map_server map (YAML + PGM) whose occupied cells are the walls; replaces scenario")
    goal_hypotheses: int = param(0, "G: score each personality over G map-frame goal headings, each person's goal a nuisance the filter integrates out (goal_headings.py); 0 = the heading estimated from the track (the paper's)")
    goal_drift_per_step: float = param(0.05, "with goal_hypotheses: probability per model step that a person's goal heading moves to each neighbouring bin")
    goal_switch_per_step: float = param(0.01, "with goal_hypotheses: probability per model step of a new goal (any heading)")
    goal_track_hypothesis: bool = param(True, "with goal_hypotheses: one more hypothesis, the heading estimated from the track (a person walking straight at a goal is then predicted with their exact heading, not a bin's centre)")
    model_path: str = param("", "behaviour-model weights (.pt), or a shipped model by name: empty = the simulation model, 'walkers' = the model for real pedestrians")

    def validate(self) -> None:
        if self.grid not in GRIDS:
            raise ConfigError(f"grid: {self.grid!r} is not one of {', '.join(GRIDS)}")
        if self.likelihood not in LIKELIHOODS:
            raise ConfigError(f"likelihood: {self.likelihood!r} is not one of {', '.join(LIKELIHOODS)}")
        if self.max_agents < 1:
            raise ConfigError(f"max_agents: must be >= 1, got {self.max_agents}")
        if self.num_personalities < 1:
            raise ConfigError(f"num_personalities: must be >= 1, got {self.num_personalities}")
        for name in ("sigma_mps", "alpha", "error_correlation_steps", "forget_after_s"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ConfigError(f"{name}: must be finite and >= 0, got {getattr(self, name)}")
        if not self.max_gap_s > 0:
            raise ConfigError(f"max_gap_s: must be > 0, got {self.max_gap_s}")
        self.goal_config()

    def goal_config(self) -> GoalHeadingConfig:
        """The goal-heading hypotheses (raises ConfigError on bad values)."""
        return GoalHeadingConfig(self.goal_hypotheses, self.goal_drift_per_step, self.goal_switch_per_step,
                                 self.goal_track_hypothesis)


@dataclass(frozen=True)
class BeliefReport:
    """Beliefs of the people of one update, row for row with `ids`."""

    stamp_s: float
    ids: np.ndarray              # (N,)
    probabilities: np.ndarray    # (N, M)
    expected_pen: np.ndarray     # (N, 3)
    entropy_nats: np.ndarray     # (N,)
    num_updates: np.ndarray      # (N,)
    scored: np.ndarray           # (N,) bool: this update moved the belief


def make_grid(config: EstimatorConfig, space: personality.ParameterSpace = personality.PAPER_SPACE
              ) -> tuple[np.ndarray, list[str]]:
    """(M, 3) representative personalities of `space`'s prior (the model's) and their labels ('' when unnamed)."""
    if config.grid == "categories":
        return personality.category_grid(), list(personality.CATEGORY_NAMES)
    return space.representative_grid(config.num_personalities, config.grid_seed), [""] * config.num_personalities


def configured_walls(config: EstimatorConfig) -> Walls:
    """The walls of `map_yaml` when set, else of the built-in `scenario` ('open': none)."""
    from .scenarios import make_world          # only needed when no walls are given

    return make_world(config.scenario, config.map_yaml).walls


def likelihood_scales(config: EstimatorConfig, metadata: dict[str, Any]) -> dict[str, float]:
    """The likelihood's scales: configured ones, or the model file's calibrated ones where the config says 0.

    'robust' also gets "weight", 1 / the calibrated error correlation time (1 when the model
    file has none), which tempers its speed term as sqrt(tau) tempers a Gaussian's scale.
    """
    calibration = metadata.get("calibration", {})
    scales = {}
    for name in LIKELIHOOD_SCALES[config.likelihood]:
        if name == "weight":         # 1 / the correlation time: configured, or the model file's
            steps = config.error_correlation_steps or float(calibration.get("error_correlation_steps", 1.0))
            scales[name] = 1.0 / max(steps, 1.0)
            continue
        configured = config.alpha if name == "alpha" else config.sigma_mps
        calibrated = calibration.get(name)
        if configured <= 0 and not calibrated:
            raise ConfigError(f"{'alpha' if name == 'alpha' else 'sigma_mps'}: 0 asks for the model's calibrated "
                              f"{name}, but the model file has none; set it")
        scales[name] = float(configured if configured > 0 else calibrated)
    return scales


def distance_bands(enabled: bool, metadata: dict[str, Any]) -> RobotDistanceBands | None:
    """The model file's calibrated robot-distance bands when `enabled` and it has them, else None."""
    entry = metadata.get("calibration", {}).get("robot_distance_bands")
    if not enabled or entry is None:
        return None
    try:
        return RobotDistanceBands.from_dict(entry)
    except EstimatorError as err:
        raise ConfigError(f"robot_distance_bands: the model file's {err}") from err


class PersonalityEstimator:
    """Per-person beliefs over M personalities from a stream of Observations."""

    def __init__(self, config: EstimatorConfig, model: BehaviourModel | None = None,
                 metadata: dict[str, Any] | None = None, walls: Walls | None = None,
                 grid: np.ndarray | None = None) -> None:
        """`grid` (M, 3) replaces the configured grid (e.g. the true personalities, to measure errors)."""
        config.validate()
        if model is None:
            model, metadata = load_model(SHIPPED_MODELS.get(config.model_path, Path(config.model_path)))
        self.config = config
        self.model = model.eval()
        self.metadata = metadata or {}
        self.scales = likelihood_scales(config, self.metadata)
        self.bands = distance_bands(config.robot_distance_bands, self.metadata)
        self.space = personality_space_of(self.metadata)   # what a PEN of this model's means in ORCA terms
        if grid is None:
            grid, self.labels = make_grid(config, self.space)
        else:
            self.labels = [""] * len(grid)
        self.grid = np.asarray(grid, dtype=float)
        self.grid_t = torch.as_tensor(grid, dtype=torch.float32)
        self.walls = walls if walls is not None else configured_walls(config)
        beliefs = BeliefConfig(config.forgetting, config.min_log_prob)
        self.tracks = TrackBeliefs(len(grid), TrackConfig(config.forget_after_s, beliefs))
        self.histories = TrackHistories(config.max_gap_s, config.forget_after_s)
        self.resampler = TickResampler(config.max_gap_s)
        self.goals = config.goal_config()
        self.goal_beliefs = GoalHeadingBeliefs(len(grid), self.goals) if self.goals.enabled else None
        self._predicted_per_goal: dict[int, np.ndarray] = {}   # id -> (M, H, 2) with goal hypotheses
        self.dropped_agents = 0          # people dropped beyond max_agents, over all messages
        self._predicted: dict[int, np.ndarray] = {}       # id -> (M, 2) map-frame velocity for the next update
        self._robot_distance: dict[int, float] = {}       # id -> distance to the robot (m) when predicted; NaN = no robot
        self._predicted_stamp = -math.inf
        self._scorable: set[int] = set()                  # ids whose prediction came from a full, unpadded history
        self._stamp = -math.inf

    @property
    def num_personalities(self) -> int:
        return len(self.grid)

    def use_walls(self, walls: Walls) -> None:
        """Cast the rays against `walls` from the next update on (e.g. a map that just arrived)."""
        self.walls = walls

    def predictions(self) -> dict[int, np.ndarray]:
        """Track id -> (M, 2) map-frame velocity predicted for the next update, per personality."""
        return dict(self._predicted)

    def observe(self, obs: Observation) -> list[BeliefReport]:
        """A tracker's message at any rate: one report per model step it completes (see resample.py).

        Raises EstimatorError (nothing changes) for non-finite values, duplicate ids, bad
        shapes or a stamp not after the previous message.
        """
        return [self.update(tick) for tick in self.ticks(obs)]

    def ticks(self, obs: Observation) -> list[Observation]:
        """The model steps a tracker's message completes (`observe` updates on each; a caller that
        wants each step's `predictions` first calls `update` itself)."""
        return self.resampler.add(self._nearest(obs))

    def _nearest(self, obs: Observation) -> Observation:
        """`obs` with at most max_agents people: the nearest to the robot (to the crowd's median without one)."""
        positions = np.asarray(obs.positions, dtype=float)
        excess = len(positions) - self.config.max_agents
        if excess <= 0:
            return obs
        centre = obs.robot_position if obs.robot_position is not None else np.nanmedian(positions, axis=0)
        keep = nearest_rows(positions, centre, self.config.max_agents)
        self.dropped_agents += excess
        return Observation(obs.stamp_s, np.asarray(obs.ids)[keep], positions[keep],
                           np.asarray(obs.velocities, dtype=float)[keep], obs.robot_position, obs.robot_velocity)

    def update(self, obs: Observation) -> BeliefReport:
        """Score, fold in and predict for one model step (DT_S after the previous one; `observe`
        puts any tracker's messages on these steps).

        Raises EstimatorError (nothing changes) for non-finite values, duplicate ids, bad
        shapes or a stamp not after the previous one.
        """
        ids = check_observation(obs, self._stamp)
        scored_rows, log_likelihood = self._score(ids, obs)
        self.tracks.observe(ids, log_likelihood, obs.stamp_s)
        self._remember(ids, obs)
        self._predict(ids, obs)
        return self._report(ids, obs.stamp_s, scored_rows)

    # ---- steps ---------------------------------------------------------------------
    def _score(self, ids: np.ndarray, obs: Observation) -> tuple[np.ndarray, torch.Tensor]:
        """Log-likelihood rows (N, M); NaN rows (no prediction to compare) leave a belief unchanged."""
        log_likelihood = torch.full((len(ids), self.num_personalities), math.nan, dtype=torch.float64)
        consecutive = obs.stamp_s - self._predicted_stamp <= TICK_GAP_S
        rows = np.array([consecutive and int(i) in self._scorable for i in ids], dtype=bool)
        if not rows.any():
            return rows, log_likelihood
        observed = torch.as_tensor(np.asarray(obs.velocities, dtype=float)[rows])
        distance = np.array([self._robot_distance[int(i)] for i in ids[rows]])
        if self.goal_beliefs is None:
            predicted = torch.as_tensor(np.stack([self._predicted[int(i)] for i in ids[rows]]))
            scores = banded_log_likelihood(self.config.likelihood, observed, predicted, self.scales, self.bands, distance)
        else:
            per_goal = torch.as_tensor(np.stack([self._predicted_per_goal[int(i)] for i in ids[rows]]))  # (R, M, H, 2)
            count, m, h = per_goal.shape[:3]
            flat = banded_log_likelihood(self.config.likelihood, observed, per_goal.reshape(count, m * h, 2),
                                         self.scales, self.bands, distance)
            scores = self.goal_beliefs.score(ids[rows], flat.reshape(count, m, h))
        log_likelihood[torch.as_tensor(rows)] = scores
        return rows, log_likelihood

    def _remember(self, ids: np.ndarray, obs: Observation) -> None:
        self.histories.update(obs.stamp_s, ids, np.asarray(obs.positions, dtype=float), obs.robot_position)
        self._stamp = obs.stamp_s

    def _predict(self, ids: np.ndarray, obs: Observation) -> None:
        self._predicted, self._predicted_per_goal, self._scorable = {}, {}, set()
        self._predicted_stamp = obs.stamp_s
        if len(ids) == 0:
            return
        positions = np.asarray(obs.positions, dtype=float)
        robot = np.full(2, np.nan) if obs.robot_position is None else np.asarray(obs.robot_position, dtype=float)
        self._robot_distance = dict(zip(np.asarray(ids).tolist(), np.linalg.norm(positions - robot, axis=1).tolist()))
        hist, velocities = self.histories.arrays(ids, np.asarray(obs.velocities, dtype=float), obs.robot_velocity)
        features = observed_features(hist, velocities, len(ids), self.walls, self.model.config.own_speed)
        # A track shorter than the history is padded as if the person had stood still before it began:
        # its prediction (a start from rest) would score a walker as slow, so it is not scored.
        complete = self.histories.complete(ids)
        self._scorable = set(np.asarray(ids)[complete].tolist())
        if self.goal_beliefs is not None:
            self._predict_per_goal(ids, features, hist, velocities, complete)
            return
        with torch.inference_mode():
            _, mu = self.model.predict_all(features, self.grid_t)                  # (N, M, 2) ego
        world = to_world(mu.double().numpy(), features.facing_yaw.astype(float)[:, None])
        self._predicted = {int(k): world[row] for row, k in enumerate(ids)}

    def _predict_per_goal(self, ids: np.ndarray, features: Features, hist: np.ndarray, velocities: np.ndarray,
                          complete: np.ndarray) -> None:
        """Predictions under every goal hypothesis (M, H, 2); the reported (M, 2) is their mean under b(h | j)."""
        assert self.goal_beliefs is not None
        num = len(ids)
        own = subject_velocities(hist, velocities, num, self.model.config.own_speed)[:num]
        moving = np.linalg.norm(own, axis=-1) >= MIN_FACING_SPEED_MPS   # the test facing_yaw makes
        expanded = expand_headings(features, moving, self.goals)
        with torch.inference_mode():
            _, mu = self.model.predict_all(expanded, self.grid_t)                  # (H*N, M, 2) ego
        world = to_world(mu.double().numpy(), expanded.facing_yaw.astype(float)[:, None])
        per_goal = world.reshape(self.goals.count, num, -1, 2).transpose(1, 2, 0, 3)   # (N, M, H, 2)
        self.goal_beliefs.restart(np.asarray(ids)[~complete])
        self.goal_beliefs.keep_only(self.histories.ids())
        self._predicted_per_goal = {int(k): per_goal[row] for row, k in enumerate(ids)}
        mean = np.einsum("nmg,nmgc->nmc", self.goal_beliefs.predictive(ids).exp().numpy(), per_goal)
        self._predicted = {int(k): mean[row] for row, k in enumerate(ids)}

    def _report(self, ids: np.ndarray, stamp_s: float, scored: np.ndarray) -> BeliefReport:
        log_b = self.tracks.log_beliefs(ids)
        return BeliefReport(
            stamp_s=stamp_s, ids=ids, probabilities=log_b.exp().numpy(),
            expected_pen=belief.expected_personality(log_b, self.grid).numpy(),
            entropy_nats=belief.entropy(log_b).numpy(),
            num_updates=np.array([self.tracks.num_updates(int(i)) for i in ids], dtype=np.int64),
            scored=scored)


class TrackHistories:
    """The last T_H+1 positions of every track and of the robot, DT_S apart, as the model needs them.

    A track missing for a few steps (at most `max_gap_s`) gets those steps by linear
    interpolation; one unseen for longer restarts (its old path says nothing now); one
    unseen for longer than `forget_after_s` (when > 0) is dropped.
    """

    def __init__(self, max_gap_s: float, forget_after_s: float = 0.0) -> None:
        self.max_gap_s = max_gap_s
        self.forget_after_s = forget_after_s
        self._tracks: dict[int, np.ndarray] = {}    # id -> (T_H+1, 2), oldest first, padded at the front
        self._steps: dict[int, int] = {}            # id -> model steps its track really covers (no padding)
        self._last_seen: dict[int, float] = {}
        self._robot: np.ndarray | None = None
        self._stamp = -math.inf

    @staticmethod
    def _append(track: np.ndarray | None, position: np.ndarray, elapsed_s: float = DT_S) -> np.ndarray:
        """A track moved on by the steps in `elapsed_s`, `position` last (the steps between it and the
        previous end interpolated); a new one stands still at `position`."""
        position = np.asarray(position, dtype=float)
        if track is None:
            return np.repeat(position[None], T_H + 1, axis=0)
        steps = min(max(1, round(elapsed_s / DT_S)), T_H + 1)
        fractions = np.arange(1, steps + 1)[:, None] / steps
        return np.concatenate([track, track[-1] + fractions * (position - track[-1])])[-(T_H + 1):]

    def update(self, stamp_s: float, ids: np.ndarray, positions: np.ndarray, robot_position: np.ndarray | None) -> None:
        """Append one instant: positions (N, 2) of `ids` (N,) and the robot's (2,) or None."""
        for key, position in zip(np.asarray(ids).tolist(), positions):
            track = self._tracks.get(key)
            elapsed = stamp_s - self._last_seen.get(key, stamp_s)
            if track is not None and elapsed > self.max_gap_s:
                track = None  # back after a gap: its old path says nothing now
            self._tracks[key] = self._append(track, position, elapsed)
            steps = 0 if track is None else min(max(1, round(elapsed / DT_S)), T_H + 1)
            self._steps[key] = (0 if track is None else self._steps[key]) + steps
            self._last_seen[key] = stamp_s
        if robot_position is None:
            self._robot = None
        else:
            fresh = self._robot is None or stamp_s - self._stamp > self.max_gap_s
            self._robot = self._append(None if fresh else self._robot, robot_position)
        self._stamp = stamp_s
        if self.forget_after_s > 0:
            for key in [k for k, t in self._last_seen.items() if stamp_s - t > self.forget_after_s]:
                del self._tracks[key], self._last_seen[key], self._steps[key]

    def ids(self) -> set[int]:
        """The tracks held (seen within forget_after_s, or all of them when it is 0)."""
        return set(self._tracks)

    def complete(self, ids: np.ndarray) -> np.ndarray:
        """(N,) whether each track's T_H+1 positions are all observed (or interpolated), none padded."""
        return np.array([self._steps.get(int(i), 0) >= T_H for i in ids], dtype=bool)

    def arrays(self, ids: np.ndarray, velocities: np.ndarray,
               robot_velocity: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """(T_H+1, A, 2) positions and (A, 2) velocities of `ids` then the robot (when known).

        Short tracks are padded with their first position (standing still before); `complete` says which are not.
        """
        tracks = [self._tracks[int(i)] for i in ids]
        if robot_velocity is not None and self._robot is not None:
            tracks.append(self._robot)
            velocities = np.concatenate([velocities, [np.asarray(robot_velocity, dtype=float)]])
        return np.stack(tracks, axis=1), velocities


def observed_features(hist: np.ndarray, velocities: np.ndarray, num_subjects: int, walls: Walls,
                      own_speed: bool = False) -> Features:
    """Model inputs of the first `num_subjects` agents of (T_H+1, A, 2) tracks, as a robot sees them.

    Headings are estimated from each track (nobody's goal is known), rays are cast in the
    robot's map against the walls and the bodies of every agent in the arrays. With
    `own_speed` a subject's own velocity is its track's last step over DT_S, as in training
    (a simulated person's velocity is what moved it), not the tracker's estimate, whose lag
    and smoothing differ from one source to the next.
    """
    velocities = subject_velocities(hist, velocities, num_subjects, own_speed)
    fallback = _unit_or(velocities, hist[-1] - hist[0])
    headings = estimate_heading(hist, fallback=fallback)
    subjects = np.arange(num_subjects)
    yaw = facing_yaw(velocities[subjects], headings[subjects])
    radii = np.full(hist.shape[1], BODY_RADIUS_M)
    rays = cast_rays(hist[-1, :num_subjects], yaw, walls, hist[-1], radii, D_H_M, NUM_RAYS, subjects)
    return build_features(hist, velocities, headings, subjects, rays, own_speed=own_speed)


def subject_velocities(hist: np.ndarray, velocities: np.ndarray, num_subjects: int, own_speed: bool) -> np.ndarray:
    """(A, 2) velocities the model sees: with `own_speed` each subject's is the last step of its track over DT_S."""
    if not own_speed:
        return velocities
    velocities = velocities.copy()   # as in training: the velocity that moved the person over the last step
    velocities[:num_subjects] = (hist[-1, :num_subjects] - hist[-2, :num_subjects]) / DT_S
    return velocities


def _unit_or(primary: np.ndarray, secondary: np.ndarray) -> np.ndarray:
    """Unit vectors of `primary` rows, `secondary` where primary is ~0, +x where both are."""
    out = np.where(np.linalg.norm(primary, axis=1, keepdims=True) > 1e-6, primary, secondary)
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    return np.where(norm > 1e-9, out / np.maximum(norm, 1e-12), np.array([1.0, 0.0]))


def category_shares(probabilities: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """(N, 3) belief mass per category (CATEGORY_NAMES order): each grid point counts for its nearest category."""
    nearest = personality.classify(grid)                                  # (M,)
    one_hot = np.eye(len(personality.CATEGORY_NAMES))[nearest]            # (M, 3)
    shares: np.ndarray = np.asarray(probabilities) @ one_hot
    return shares


def crowd_proportions(probabilities: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """(3,) expected share of each category among the N people (zeros for nobody)."""
    shares = category_shares(probabilities, grid)
    return shares.mean(axis=0) if len(shares) else np.zeros(len(personality.CATEGORY_NAMES))


def crowd_level_rule(config: EstimatorConfig, crowd_level: bool, min_crowd_size: int) -> tuple[EstimatorConfig, int]:
    """The privacy mode's one rule, for the node and the replay alike: crowd-level inference is over
    the three categories, and proportions count only over at least `min_crowd_size` scored people
    (returned as the `min_people` of `scored_proportions`; 0 outside the mode)."""
    if not crowd_level:
        return config, 0
    return replace(config, grid="categories"), min_crowd_size


def scored_proportions(report: BeliefReport, grid: np.ndarray, min_people: int = 0) -> tuple[np.ndarray, int]:
    """(3,) category shares among the report's scored people (num_updates > 0) and how many they are;
    nothing ((0,), 0) when they are fewer than `min_people` (privacy: a share of one is a belief).

    An unscored person has no category: their uniform belief would count as a guess.
    """
    scored = report.num_updates > 0
    counted = int(scored.sum())
    if counted < min_people:
        return np.zeros(0), 0
    return crowd_proportions(report.probabilities[scored], grid), counted
