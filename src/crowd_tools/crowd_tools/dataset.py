"""Sample a behaviour-model training set from the ground-truth ORCA crowd.

    python -m crowd_tools.dataset --out data/orca_train.npz [--episodes 120 --seed 0]

Each episode: a random scenario (room or ring), a random crowd size from 1 to 100 (log-
uniform), random personalities from the prior, the robot present as an agent walking to
random goals at random speeds (humans avoid it; it avoids no one), or, in a share of the
episodes (`probing_share`), a robot that probes people: it picks a person and meets them
head-on, crosses in front of them, or stands in their path, at random speeds and sideways
offsets, so the set shows how each personality reacts to an agent coming close (with random
goals those encounters are rare, and the model learned no personality in its reactions). With
`near_robot_first` the subjects of a step are the people within d_H of the robot first, then
others at random. With `counterfactuals` c > 0 every sampled subject also gets c labels for
other personalities from the prior: the velocity ORCA would give the same person, in the same
state, with that personality's parameters. In the plain samples a person's own track already
tells their speed, so a model can predict from the track and learn little of phi; at a fixed
state only phi changes the label, which is how the estimator uses the model (one step, the
track given, M personalities scored). With `heading_noise_share` s > 0, the humans of that share
of the episodes walk ORCA's velocity rotated by N(0, sigma^2) (`heading_noise_rad`), as the
simulator's learned-model humans walk NN_F's output rotated by it; their label stays the
velocity ORCA chose. Without such samples the model reads a wavering track as a slow person:
learned-model humans under the paper's sigma = pi/6 slowed from 1.1 to 0.3 m/s within a minute,
and their personality no longer showed in how they walked. At every sampled step, each
subject's model inputs are built exactly as the estimator builds them, with the intended
heading either from the goal or estimated from the track (half each), and the label is the
velocity ORCA gives it in the next step, in its ego frame. `personality_space` "walkers" draws
the crowd from the walkers' personality space (re-fitted to real walking) and `stop_rate_per_min` makes
walking people stop to stand a while, `inertia_s` relaxes their velocity toward ORCA's choice
(labels too), and `own_speed` keeps the own speed in the inputs: the crowds of the model for
real pedestrians.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import dataclasses

import numpy as np
from personality_estimator import personality
from personality_estimator.features import build_features, estimate_heading, facing_yaw, to_ego, to_world
from personality_estimator.training_set import HEADING_ESTIMATED, HEADING_FROM_GOAL, TrainingSet
from personality_estimator.units import D_H_M, D_R_M, T_H
from tqdm import tqdm

from .errors import CrowdToolsError
from crowd_sim_node.orca import orca_velocities
from crowd_sim_node.simulation import OrcaMotion, SimConfig, Simulation

GENERATOR_VERSION = 3
PROBE_MODES = ("head-on", "crossing", "standing")


@dataclass(frozen=True)
class DatasetConfig:
    episodes: int = 120
    steps_per_episode: int = 240
    sample_every_steps: int = 2        # consecutive steps are nearly duplicates
    max_subjects_per_step: int = 24    # keeps dense crowds from swamping the set
    min_humans: int = 1
    max_humans: int = 100
    scenarios: tuple[str, ...] = ("room", "ring")
    seed: int = 0
    probing_share: float = 0.0         # share of episodes whose robot probes people (the rest: random goals)
    near_robot_first: bool = False     # subjects within d_H of the robot are sampled first
    counterfactuals: int = 0           # extra labels per subject: ORCA's velocity with another personality
    heading_noise_share: float = 0.0   # share of episodes whose humans walk ORCA's velocity with heading noise
    heading_noise_rad: float = np.pi / 6   # its sigma (the paper's simulator noise)
    personality_space: str = "paper"   # the PEN <-> ORCA mapping the crowd walks by (personality.PARAMETER_SPACES)
    stop_rate_per_min: float = 0.0     # walking people stop to stand a while this often (SimConfig)
    inertia_s: float = 0.0             # the humans' velocity relaxation time (SimConfig); labels are relaxed too
    own_speed: bool = False            # model inputs keep the own speed (features.build_features)

    def validate(self) -> None:
        if self.episodes < 1 or self.steps_per_episode <= T_H or self.sample_every_steps < 1:
            raise CrowdToolsError("episodes must be >= 1, steps_per_episode > T_H and sample_every_steps >= 1")
        if not 1 <= self.min_humans <= self.max_humans:
            raise CrowdToolsError(f"min_humans/max_humans: need 1 <= {self.min_humans} <= {self.max_humans}")
        if self.counterfactuals < 0:
            raise CrowdToolsError(f"counterfactuals: must be >= 0, got {self.counterfactuals}")
        if not 0.0 <= self.probing_share <= 1.0:
            raise CrowdToolsError(f"probing_share: must be in [0, 1], got {self.probing_share}")
        if not 0.0 <= self.heading_noise_share <= 1.0 or not self.heading_noise_rad >= 0.0:
            raise CrowdToolsError(f"heading_noise_share must be in [0, 1] and heading_noise_rad >= 0, got "
                                  f"{self.heading_noise_share}, {self.heading_noise_rad}")
        if self.personality_space not in personality.PARAMETER_SPACES:
            raise CrowdToolsError(f"personality_space: {self.personality_space!r} is not one of "
                                  f"{', '.join(personality.PARAMETER_SPACES)}")
        if not (self.stop_rate_per_min >= 0 and self.inertia_s >= 0):   # NaN fails too
            raise CrowdToolsError(f"stop_rate_per_min and inertia_s must be >= 0, got "
                                  f"{self.stop_rate_per_min}, {self.inertia_s}")


class NoisyOrcaMotion(OrcaMotion):
    """ORCA's velocity rotated by Gaussian heading noise: what the person intended stays in `intended`."""

    name = "orca-noisy"

    def __init__(self, heading_noise_rad: float, rng: np.random.Generator) -> None:
        self.heading_noise_rad, self.rng = heading_noise_rad, rng
        self.intended = np.zeros((0, 2))

    def human_velocities(self, sim: Simulation, pref_velocities: np.ndarray) -> np.ndarray:
        self.intended = super().human_velocities(sim, pref_velocities)
        return to_world(self.intended, self.rng.normal(0.0, self.heading_noise_rad, len(self.intended)))


class RandomGoalRobot:
    """The robot of the training episodes: straight to random goals at random speeds."""

    def __init__(self, sim: Simulation, rng: np.random.Generator) -> None:
        self.sim, self.rng = sim, rng
        self.goal = sim.scenario.sample_free(1, rng, margin_m=1.0)[0]
        self.speed_mps = rng.uniform(0.3, sim.config.robot_max_speed_mps)

    def command(self) -> np.ndarray:
        """Body-frame velocity toward the goal (the robot never turns, so body = map frame)."""
        to_goal = self.goal - self.sim.robot_position
        dist = float(np.linalg.norm(to_goal))
        if dist < 0.5:
            self.goal = self.sim.scenario.sample_free(1, self.rng, margin_m=1.0)[0]
            self.speed_mps = self.rng.uniform(0.3, self.sim.config.robot_max_speed_mps)
        velocity: np.ndarray = to_goal / max(dist, 1e-9) * self.speed_mps
        return velocity


class ProbingRobot:
    """The robot of the probing episodes: picks a person in range and walks to meet them (head-on
    or crossing in front at a sideways offset of 0-2 m, 0.3-1.5 m/s) or to stand 1-4 m in their
    path, for 4-12 s; then another person. It avoids no one, as in the random-goal episodes."""

    def __init__(self, sim: Simulation, rng: np.random.Generator) -> None:
        self.sim, self.rng = sim, rng
        self.fallback = RandomGoalRobot(sim, rng)
        self.target, self.until_step = -1, 0

    def _pick(self) -> None:
        sim, rng = self.sim, self.rng
        distance = np.linalg.norm(sim.positions[: sim.num_humans] - sim.robot_position, axis=1)
        in_range = np.flatnonzero(distance < D_R_M)
        self.target = int(rng.choice(in_range)) if len(in_range) else -1
        self.mode = str(rng.choice(PROBE_MODES))
        self.speed_mps = rng.uniform(0.3, sim.config.robot_max_speed_mps)
        self.offset_m = rng.uniform(-2.0, 2.0)
        self.ahead_m = rng.uniform(1.0, 4.0)
        self.until_step = sim.step_index + int(rng.uniform(4.0, 12.0) / sim.config.dt_s)

    def command(self) -> np.ndarray:
        """Map-frame velocity (the robot never turns, so body = map frame)."""
        sim = self.sim
        if self.target < 0 or sim.step_index >= self.until_step:
            self._pick()
        if self.target < 0:
            return self.fallback.command()
        position, velocity = sim.positions[self.target], sim.velocities[self.target]
        speed = float(np.linalg.norm(velocity))
        along = velocity / speed if speed > 0.1 else np.array([np.cos(sim.facing_yaw[self.target]),
                                                                np.sin(sim.facing_yaw[self.target])])
        side = np.array([-along[1], along[0]])
        if self.mode == "standing":
            aim, top_speed = position + self.ahead_m * along, self.speed_mps
        else:   # meet the person where they will be, offset sideways (crossing: aim ahead of them)
            to_person = position - sim.robot_position
            lead_s = float(np.linalg.norm(to_person)) / (self.speed_mps + max(speed, 0.1))
            aim = position + velocity * lead_s + self.offset_m * side
            if self.mode == "crossing":
                aim = aim + self.ahead_m * 0.5 * along
            top_speed = self.speed_mps
        to_aim = aim - sim.robot_position
        distance = float(np.linalg.norm(to_aim))
        if self.mode == "standing" and distance < 0.3:
            return np.zeros(2)
        command: np.ndarray = to_aim / max(distance, 1e-9) * min(top_speed, distance / sim.config.dt_s)
        return command


def counterfactual_velocities(sim: Simulation, subjects: np.ndarray, parameters: np.ndarray,
                              max_neighbors: np.ndarray) -> np.ndarray:
    """Map-frame velocities (S, 2) that ORCA gives `subjects` in the present state if they had the
    ORCA `parameters` (S, 5; personality.PARAMETER_NAMES order) and `max_neighbors` (S,) instead of
    their own; everyone else keeps theirs. Preferred velocities without RVO2's jitter (the
    simulator's random stream is left alone). The sim is not changed."""
    agents, config = sim.orca_agents, sim.config
    radius, max_speed = agents.radius_m.copy(), agents.max_speed_mps.copy()
    neighbor_dist, neighbors, horizon = agents.neighbor_dist_m.copy(), agents.max_neighbors.copy(), agents.time_horizon_s.copy()
    neighbor_dist[subjects], neighbors[subjects] = parameters[:, 0], max_neighbors
    horizon[subjects], radius[subjects] = parameters[:, 2], parameters[:, 3]
    max_speed[subjects] = parameters[:, 4] * config.max_speed_ratio
    changed = dataclasses.replace(agents, radius_m=radius, max_speed_mps=max_speed, neighbor_dist_m=neighbor_dist,
                                  max_neighbors=neighbors, time_horizon_s=horizon)
    preferred = np.concatenate([sim.preferred_velocities(max_speed, jitter=False), sim.velocities[-1:]])
    chosen: np.ndarray = orca_velocities(sim.positions, sim.velocities, preferred, changed, sim.obstacles,
                                         config.dt_s)[subjects]
    return chosen


def choose_subjects(sim: Simulation, count: int, near_robot_first: bool, rng: np.random.Generator) -> np.ndarray:
    """`count` distinct subjects (sorted): at random, or those within d_H of the robot first."""
    n = sim.num_humans
    if not near_robot_first:
        return np.sort(rng.choice(n, size=count, replace=False))
    near = np.flatnonzero(np.linalg.norm(sim.positions[:n] - sim.robot_position, axis=1) < D_H_M)
    near = rng.permutation(near)[:count]
    others = np.setdiff1d(np.arange(n), near)
    return np.sort(np.concatenate([near, rng.choice(others, size=count - len(near), replace=False)]))


def sample_episode(episode: int, config: DatasetConfig, rng: np.random.Generator) -> TrainingSet | None:
    """One episode's samples, or None when it produced none."""
    num_humans = int(np.clip(np.round(np.exp(rng.uniform(np.log(config.min_humans), np.log(config.max_humans + 0.5)))),
                             config.min_humans, config.max_humans))
    scenario = str(rng.choice(config.scenarios))
    noisy = rng.uniform() < config.heading_noise_share if config.heading_noise_share > 0 else False
    motion = NoisyOrcaMotion(config.heading_noise_rad, rng) if noisy else None
    sim = Simulation(SimConfig(scenario=scenario, num_humans=num_humans, seed=int(rng.integers(2**31)),
                               personality_space=config.personality_space,
                               stop_rate_per_min=config.stop_rate_per_min, inertia_s=config.inertia_s), motion)
    space = personality.parameter_space(config.personality_space)
    probing = rng.uniform() < config.probing_share if config.probing_share > 0 else False
    robot = ProbingRobot(sim, rng) if probing else RandomGoalRobot(sim, rng)
    phi_all = np.array([h.expression.pen_expressed for h in sim.humans])
    parts = []
    for step in range(config.steps_per_episode):
        sample = step > T_H and step % config.sample_every_steps == 0
        if sample:
            count = min(num_humans, config.max_subjects_per_step)
            subjects = choose_subjects(sim, count, config.near_robot_first, rng)
            headings = sim.goal_headings()
            source = rng.integers(0, 2, size=count)
            estimated = estimate_heading(sim.history[:, subjects], fallback=headings[subjects])
            headings[subjects] = np.where((source == HEADING_ESTIMATED)[:, None], estimated, headings[subjects])
            yaw = facing_yaw(sim.velocities[subjects], headings[subjects])
            rays = sim.agent_rays(subjects, yaw)
            features = build_features(sim.history, sim.velocities, headings, subjects, rays, own_speed=config.own_speed)
            current = sim.velocities[subjects].copy()
            sources = np.where(source, HEADING_ESTIMATED, HEADING_FROM_GOAL)
            for _ in range(config.counterfactuals):
                expressions = [space.express(pen) for pen in space.sample_prior_pen(count, rng)]
                velocity = sim.relaxed(current, counterfactual_velocities(
                    sim, subjects, np.array([e.parameters for e in expressions]), np.array([e.max_neighbors for e in expressions])))
                parts.append(TrainingSet.from_features(
                    features, np.array([e.pen_expressed for e in expressions]),
                    to_ego(velocity, features.facing_yaw.astype(float)), np.full(count, episode), sources))
        sim.step(robot.command(), 0.0)
        if sample:
            chosen = sim.relaxed(current, motion.intended[subjects]) if motion is not None else sim.velocities[subjects]
            target = to_ego(chosen, features.facing_yaw.astype(float))
            parts.append(TrainingSet.from_features(features, phi_all[subjects], target, np.full(count, episode), sources))
    return TrainingSet.concatenate(parts, {}) if parts else None


def generate(config: DatasetConfig, progress: bool = True) -> TrainingSet:
    """The whole training set, seeded by `config.seed`."""
    config.validate()
    rng = np.random.default_rng(config.seed)
    start = time.perf_counter()
    parts = [p for e in tqdm(range(config.episodes), desc="episodes", disable=not progress)
             if (p := sample_episode(e, config, rng)) is not None]
    metadata = {
        "generator": "crowd_tools.dataset", "generator_version": GENERATOR_VERSION,
        "config": {k: list(v) if isinstance(v, tuple) else v for k, v in config.__dict__.items()},
        "motion_model": "orca", "samples": int(sum(len(p) for p in parts)),
        "generation_time_s": round(time.perf_counter() - start, 1),
        "machine": f"{platform.node()} {platform.machine()}", "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    return TrainingSet.concatenate(parts, metadata)


def main(argv: Sequence[str] | None = None) -> int:
    defaults = DatasetConfig()
    parser = argparse.ArgumentParser(prog="python -m crowd_tools.dataset", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="training set file to write (.npz)")
    parser.add_argument("--episodes", type=int, default=defaults.episodes)
    parser.add_argument("--steps-per-episode", type=int, default=defaults.steps_per_episode)
    parser.add_argument("--seed", type=int, default=defaults.seed)
    parser.add_argument("--probing-share", type=float, default=defaults.probing_share,
                        help="share of episodes whose robot probes people (meets, crosses, stands in their path)")
    parser.add_argument("--near-robot-first", action="store_true",
                        help="sample the people within d_H of the robot first at every step")
    parser.add_argument("--counterfactuals", type=int, default=defaults.counterfactuals,
                        help="extra labels per subject: ORCA's velocity in the same state with another personality")
    parser.add_argument("--heading-noise-share", type=float, default=defaults.heading_noise_share,
                        help="share of episodes whose humans walk ORCA's velocity with Gaussian heading noise")
    parser.add_argument("--heading-noise-rad", type=float, default=defaults.heading_noise_rad,
                        help="sigma of that noise (rad)")
    parser.add_argument("--personality-space", choices=tuple(personality.PARAMETER_SPACES), default=defaults.personality_space,
                        help="PEN <-> ORCA mapping of the crowd: 'paper' (the simulation default) or 'walkers' (re-fitted to real walking)")
    parser.add_argument("--stop-rate-per-min", type=float, default=defaults.stop_rate_per_min,
                        help="walking people stop to stand 1-20 s this often (per minute of walking)")
    parser.add_argument("--inertia-s", type=float, default=defaults.inertia_s,
                        help="the humans' velocity relaxation time (s; 0 = ORCA's instant change)")
    parser.add_argument("--own-speed", action="store_true",
                        help="model inputs keep the own speed (for walkers with inertia, whose next velocity depends on it)")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    config = DatasetConfig(episodes=args.episodes, steps_per_episode=args.steps_per_episode, seed=args.seed,
                           probing_share=args.probing_share, near_robot_first=args.near_robot_first,
                           counterfactuals=args.counterfactuals, heading_noise_share=args.heading_noise_share,
                           heading_noise_rad=args.heading_noise_rad, personality_space=args.personality_space,
                           stop_rate_per_min=args.stop_rate_per_min, inertia_s=args.inertia_s,
                           own_speed=args.own_speed)
    try:
        data = generate(config, progress=not args.no_progress)
    except CrowdToolsError as err:
        print(f"dataset: {err}", file=sys.stderr)
        return 2
    args.out.parent.mkdir(parents=True, exist_ok=True)
    data.save(args.out)
    print(f"wrote {len(data)} samples from {config.episodes} episodes to {args.out} ({data.metadata['generation_time_s']} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
