"""Sample a behaviour-model training set from the ground-truth ORCA crowd.

    python -m crowd_sim_node.dataset --out data/orca_train.npz [--episodes 120 --seed 0]

Each episode: a random scenario (room or ring), a random crowd size from 1 to 100 (log-
uniform), random personalities from the prior, the robot present as an agent walking to
random goals at random speeds (humans avoid it; it avoids no one). At every sampled step,
each subject's model inputs are built exactly as the estimator builds them, with the
intended heading either from the goal or estimated from the track (half each), and the
label is the velocity ORCA gives it in the next step, in its ego frame.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
from personality_estimator.features import build_features, estimate_heading, facing_yaw, to_ego
from personality_estimator.train import HEADING_ESTIMATED, HEADING_FROM_GOAL, TrainingSet
from personality_estimator.units import T_H
from tqdm import tqdm

from .errors import CrowdSimError
from .simulation import SimConfig, Simulation

GENERATOR_VERSION = 1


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

    def validate(self) -> None:
        if self.episodes < 1 or self.steps_per_episode <= T_H or self.sample_every_steps < 1:
            raise CrowdSimError("episodes must be >= 1, steps_per_episode > T_H and sample_every_steps >= 1")
        if not 1 <= self.min_humans <= self.max_humans:
            raise CrowdSimError(f"min_humans/max_humans: need 1 <= {self.min_humans} <= {self.max_humans}")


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
        return to_goal / max(dist, 1e-9) * self.speed_mps


def sample_episode(episode: int, config: DatasetConfig, rng: np.random.Generator) -> TrainingSet | None:
    """One episode's samples, or None when it produced none."""
    num_humans = int(np.clip(np.round(np.exp(rng.uniform(np.log(config.min_humans), np.log(config.max_humans + 0.5)))),
                             config.min_humans, config.max_humans))
    scenario = str(rng.choice(config.scenarios))
    sim = Simulation(SimConfig(scenario=scenario, num_humans=num_humans, seed=int(rng.integers(2**31))))
    robot = RandomGoalRobot(sim, rng)
    phi_all = np.array([h.expression.pen_expressed for h in sim.humans])
    parts = []
    for step in range(config.steps_per_episode):
        sample = step > T_H and step % config.sample_every_steps == 0
        if sample:
            count = min(num_humans, config.max_subjects_per_step)
            subjects = np.sort(rng.choice(num_humans, size=count, replace=False))
            headings = sim.goal_headings()
            source = rng.integers(0, 2, size=count)
            estimated = estimate_heading(sim.history[:, subjects], fallback=headings[subjects])
            headings[subjects] = np.where((source == HEADING_ESTIMATED)[:, None], estimated, headings[subjects])
            yaw = facing_yaw(sim.velocities[subjects], headings[subjects])
            rays = sim.agent_rays(subjects, yaw)
            features = build_features(sim.history, sim.velocities, headings, subjects, rays)
        sim.step(robot.command(), 0.0)
        if sample:
            target = to_ego(sim.velocities[subjects], features.facing_yaw.astype(float))
            parts.append(TrainingSet.from_features(
                features, phi_all[subjects], target, np.full(count, episode), np.where(source, HEADING_ESTIMATED, HEADING_FROM_GOAL)))
    return TrainingSet.concatenate(parts, {}) if parts else None


def generate(config: DatasetConfig, progress: bool = True) -> TrainingSet:
    """The whole training set, seeded by `config.seed`."""
    config.validate()
    rng = np.random.default_rng(config.seed)
    start = time.perf_counter()
    parts = [p for e in tqdm(range(config.episodes), desc="episodes", disable=not progress)
             if (p := sample_episode(e, config, rng)) is not None]
    metadata = {
        "generator": "crowd_sim_node.dataset", "generator_version": GENERATOR_VERSION,
        "config": {k: list(v) if isinstance(v, tuple) else v for k, v in config.__dict__.items()},
        "motion_model": "orca", "samples": int(sum(len(p) for p in parts)),
        "generation_time_s": round(time.perf_counter() - start, 1),
        "machine": f"{platform.node()} {platform.machine()}", "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    return TrainingSet.concatenate(parts, metadata)


def main(argv: Sequence[str] | None = None) -> int:
    defaults = DatasetConfig()
    parser = argparse.ArgumentParser(prog="python -m crowd_sim_node.dataset", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="training set file to write (.npz)")
    parser.add_argument("--episodes", type=int, default=defaults.episodes)
    parser.add_argument("--steps-per-episode", type=int, default=defaults.steps_per_episode)
    parser.add_argument("--seed", type=int, default=defaults.seed)
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    config = DatasetConfig(episodes=args.episodes, steps_per_episode=args.steps_per_episode, seed=args.seed)
    try:
        data = generate(config, progress=not args.no_progress)
    except CrowdSimError as err:
        print(f"dataset: {err}", file=sys.stderr)
        return 2
    args.out.parent.mkdir(parents=True, exist_ok=True)
    data.save(args.out)
    print(f"wrote {len(data)} samples from {config.episodes} episodes to {args.out} ({data.metadata['generation_time_s']} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
