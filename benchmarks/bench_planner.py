"""Active planner benchmark: latency against N and K, where the time goes, the approximations
against the exact rollout, and estimation quality against K (PE/BE of short closed loops).

    python benchmarks/bench_planner.py [--quick] [--sections latency,candidates,accuracy,quality]

Everything runs in-process on one torch thread (the graph shares two cores with the simulator
and the estimator): the simulator with ORCA humans (learned humans for the quality runs), the
estimator, and the planner with the shipped behaviour model (a seeded fresh one when none
loads; latencies then hold, quality does not). The machine is shared: each row gives wall and
CPU time, and the meta the load average before and after.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import time
from typing import Any

import numpy as np
import torch
from _common import print_table, write_sections
from active_planner.comfort import ComfortConfig
from active_planner.coverage import CoverageConfig
from active_planner.seek import SeekConfig
from active_planner.planner import ActivePlanner
from active_planner.planner_io import CostConfig, PlannerConfig, PlannerObservation, body_command
from active_planner.rollout import CrowdWorld, RolloutConfig, make_learned_crowd
from crowd_sim_node.motion import LearnedMotion
from crowd_sim_node.simulation import SimConfig, Simulation
from personality_estimator import belief
from personality_estimator.errors import ModelLoadError
from personality_estimator.estimator import SHIPPED_MODEL, EstimatorConfig, Observation, PersonalityEstimator
from crowd_tools.metrics import prediction_error
from personality_estimator.model import BehaviourModel, load_model
from personality_estimator.scenarios import make_scenario
from scipy.stats import spearmanr

EXACT = RolloutConfig(reach_radius_m=math.inf, code_reuse_tolerance_mps=0.0)
# name -> (rollout, finalists K_f); the default is measured with the others against EXACT on all K.
APPROXIMATIONS: dict[str, tuple[RolloutConfig, int]] = {
    "gate, all K rolled out": (RolloutConfig(), 0),
    "gate + reuse 0.2": (RolloutConfig(code_reuse_tolerance_mps=0.2), 0),
    "gate + reuse 0.5": (RolloutConfig(code_reuse_tolerance_mps=0.5), 0),
    "gate + stride 2": (RolloutConfig(belief_stride=2), 0),
    "gate + stride 3": (RolloutConfig(belief_stride=3), 0),
    "gate + linear scoring": (RolloutConfig(belief_scoring="linear"), 0),
    "gate + reach 4 m": (RolloutConfig(reach_radius_m=4.0), 0),
    "gate + 16 finalists (default)": (RolloutConfig(), 16),
    "gate + 24 finalists": (RolloutConfig(), 24),
    "gate + 32 finalists": (RolloutConfig(), 32),
}


def shipped(path: str | None = None) -> tuple[BehaviourModel, dict[str, Any], str]:
    """The behaviour model at `path` (default: the shipped one), its metadata and a label."""
    try:
        model, metadata = load_model(path or SHIPPED_MODEL)
        return model, metadata, f"{path or 'shipped'} ({metadata.get('date_utc', '?')})"
    except ModelLoadError:
        torch.manual_seed(0)
        calibration = {"calibration": {"sigma_mps": 0.2, "sigma_speed_mps": 0.2, "alpha": 50.0}}
        return BehaviourModel().eval(), calibration, "fresh (no loadable shipped model)"


class Loop:
    """Simulator + estimator + planner in-process, one step at a time."""

    def __init__(self, scenario: str, num_humans: int, model: BehaviourModel, metadata: dict[str, Any],
                 planner_config: PlannerConfig, rollout: RolloutConfig, seed: int = 0, learned_humans: bool = False,
                 costs: CostConfig = CostConfig(), coverage: CoverageConfig = CoverageConfig(),
                 seek: SeekConfig = SeekConfig(), estimator: dict[str, Any] | None = None) -> None:
        config = SimConfig(scenario=scenario, num_humans=num_humans, seed=seed,
                           motion_model="learned" if learned_humans else "orca")
        self.sim = Simulation(config, LearnedMotion(model, config.heading_noise_rad, seed) if learned_humans else None)
        # forget_after_s 0: the simulator never reuses an id
        self.estimator = PersonalityEstimator(EstimatorConfig(**{"scenario": scenario, "forget_after_s": 0.0, **(estimator or {})}),
                                              model=model,
                                              metadata=metadata)
        scene = make_scenario(scenario)
        crowd = make_learned_crowd(model, metadata, torch.as_tensor(self.estimator.grid), scene, rollout)
        self.planner = ActivePlanner(planner_config, costs, ComfortConfig(), scene, crowd, coverage, seek=seek)
        self.last: PlannerObservation | None = None

    def step(self) -> tuple[Any, float, float]:
        sim = self.sim
        ids = sim.visible_humans()
        obs = Observation(sim.time_s, ids, sim.positions[ids].copy(), sim.velocities[ids].copy(),
                          sim.robot_position.copy(), sim.velocities[-1].copy())
        report = self.estimator.update(obs)
        self.last = PlannerObservation(sim.time_s, sim.robot_position.copy(), sim.velocities[-1].copy(), sim.robot_yaw,
                                       ids, obs.positions, obs.velocities, np.log(np.maximum(report.probabilities, 1e-300)))
        wall, cpu = time.perf_counter(), time.process_time()
        result = self.planner.plan(self.last)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        sim.step(*body_command(result.command_mps, sim.robot_yaw, self.planner.config))
        return result, wall, cpu

    def world(self) -> CrowdWorld:
        """The planner's view of the last step (for scoring the same inputs twice)."""
        obs = self.last
        hist, velocities = self.planner.histories.arrays(obs.ids, obs.velocities, obs.robot_velocity)
        return CrowdWorld(torch.as_tensor(hist, dtype=torch.float32), torch.as_tensor(velocities, dtype=torch.float32),
                          torch.as_tensor(obs.log_beliefs))


def summarise(label: dict[str, Any], results: list[Any], walls: list[float], cpus: list[float]) -> dict[str, Any]:
    phases = ("prepare", "sample", "screen", "rollout.features", "rollout.model", "rollout.score", "costs", "select")
    row = dict(label)
    row.update(in_view=float(np.mean([r.num_humans for r in results])),
               reached=float(np.mean([r.num_affected for r in results])),
               p50_ms=float(np.percentile(walls, 50) * 1e3), p95_ms=float(np.percentile(walls, 95) * 1e3),
               cpu_p50_ms=float(np.percentile(cpus, 50) * 1e3), cpu_p95_ms=float(np.percentile(cpus, 95) * 1e3))
    for phase in phases:
        row[f"{phase.split('.')[-1]}_ms"] = float(np.mean([r.timings_s.get(phase, 0.0) for r in results]) * 1e3)
    return row


def latency_rows(model, metadata, quick: bool) -> list[dict[str, Any]]:
    warm, measured = (20, 15) if quick else (40, 40)
    rows = []
    default = PlannerConfig()
    information = RolloutConfig().information
    runs = [(scenario, n, default.finalists, information) for scenario in ("room", "ring") for n in (1, 10, 30, 100)]
    runs += [("room", 30, 0, information), ("room", 100, 0, information)]   # the baseline: every candidate rolled out
    runs += [("room", 30, default.finalists, "plugin"), ("room", 100, default.finalists, "plugin")]  # the paper's C_active
    for scenario, n, finalists, measure in runs:
        loop = Loop(scenario, n, model, metadata, PlannerConfig(finalists=finalists), RolloutConfig(information=measure))
        for _ in range(warm):
            loop.step()
        results, walls, cpus = zip(*(loop.step() for _ in range(measured)))
        rows.append(summarise(dict(world=scenario, N=n, K=default.num_samples, K_f=finalists or default.num_samples,
                                   information=measure), list(results), list(walls), list(cpus)))
    rows += crowd_in_view_rows(model, metadata, measured)
    return rows


def crowd_in_view_rows(model, metadata, measured: int) -> list[dict[str, Any]]:
    """All N humans in the planner's input: spread within 8 m of the robot (12 m for 100), walking straight."""
    scene = make_scenario("room")
    rows = []
    for n in (1, 10, 30, 100):
        rng = np.random.default_rng(n)
        radius = 8.0 if n <= 30 else 12.0
        positions: list[np.ndarray] = []
        while len(positions) < n:
            p = rng.uniform(-radius, radius, 2)
            if 1.5 < np.linalg.norm(p) < radius and all(np.linalg.norm(p - q) > 0.8 for q in positions):
                positions.append(p)
        robot = np.zeros(2)
        start = np.array(positions).reshape(-1, 2)
        angle = rng.uniform(0.0, 2 * np.pi, n)
        velocities = 1.2 * np.stack([np.cos(angle), np.sin(angle)], axis=1)
        grid = PersonalityEstimator(EstimatorConfig(), model=model, metadata=metadata).grid
        planner = ActivePlanner(PlannerConfig(), CostConfig(), ComfortConfig(), scene,
                                make_learned_crowd(model, metadata, torch.as_tensor(grid), scene, RolloutConfig()))
        log_beliefs = np.full((n, len(grid)), -math.log(len(grid)))
        results, walls, cpus = [], [], []
        for step in range(measured + 5):
            obs = PlannerObservation(step * 0.25, robot, np.array([0.5, 0.0]), 0.0, np.arange(n),
                                     start + velocities * step * 0.25, velocities, log_beliefs)
            wall, cpu = time.perf_counter(), time.process_time()
            result = planner.plan(obs)
            if step >= 5:
                results.append(result)
                walls.append(time.perf_counter() - wall)
                cpus.append(time.process_time() - cpu)
        rows.append(summarise(dict(world=f"in view (r<={radius:.0f} m)", N=n, K=64, K_f=PlannerConfig().finalists),
                              results, walls, cpus))
    return rows


def candidate_rows(model, metadata, quick: bool) -> list[dict[str, Any]]:
    rows = []
    for k in (16, 32, 64, 128) if quick else (16, 32, 64, 128, 256):
        loop = Loop("room", 30, model, metadata, PlannerConfig(num_samples=k), RolloutConfig())
        for _ in range(30):
            loop.step()
        results, walls, cpus = zip(*(loop.step() for _ in range(15 if quick else 30)))
        rows.append(summarise(dict(world="room", N=30, K=k, K_f=min(k, PlannerConfig().finalists)),
                              list(results), list(walls), list(cpus)))
    return rows


def accuracy_rows(model, metadata, quick: bool) -> list[dict[str, Any]]:
    """Every approximation against the exact rollout on the same inputs and the same candidates.

    agree: the same candidate wins; regret: the exact cost of the chosen candidate above the
    exact minimum; entropy_err: mean |H(b_{t+T_R})| error per (candidate, human), nats; rank and
    entropy_err over the candidates an approximation rolls out (its finalists).
    """
    cases = [("room", 30, 4 if quick else 8, False), ("ring", 30, 4 if quick else 8, False),
             ("room", 100, 2 if quick else 4, False), ("room", 30, 4 if quick else 8, True)]
    rows = []
    for scenario, n, count, learned in cases:
        per_config: dict[str, list[dict[str, float]]] = {name: [] for name in APPROXIMATIONS}
        loop = Loop(scenario, n, model, metadata, PlannerConfig(), RolloutConfig(), seed=1, learned_humans=learned)
        scorers = {name: replace_crowd(loop.planner, model, metadata, loop.estimator.grid, scenario, config, finalists)
                   for name, (config, finalists) in {**APPROXIMATIONS, "exact": (EXACT, 0)}.items()}
        for index in range(60 + 20 * count):
            result, _, _ = loop.step()
            if index < 60 or (index - 60) % 20:
                continue
            world, paths, goal = loop.world(), torch.as_tensor(result.candidate_paths), result.goal
            cpu = time.process_time()
            exact_costs, exact_prediction = scorers["exact"].score(world, paths, goal, 1.0)
            exact_cpu = time.process_time() - cpu
            exact_total = sum(exact_costs.values()).numpy()
            exact_entropy = belief.entropy(exact_prediction.tentative_log_beliefs)
            for name in APPROXIMATIONS:
                cpu = time.process_time()
                costs, prediction = scorers[name].score(world, paths, goal, 1.0)
                cpu = time.process_time() - cpu
                total = sum(costs.values()).numpy()
                best = int(np.argmin(total))
                rolled = torch.as_tensor(np.flatnonzero(np.isfinite(total)))    # the finalists (all K without a screen)
                per_config[name].append(dict(
                    rank=spearmanr(exact_total[rolled], total[rolled]).statistic,
                    active_rank=spearmanr(exact_costs["active"][rolled].numpy(), costs["active"][rolled].numpy()).statistic,
                    agree=float(best == int(np.argmin(exact_total))), regret=float(exact_total[best] - exact_total.min()),
                    entropy_err=float((belief.entropy(prediction.tentative_log_beliefs) - exact_entropy[rolled]).abs().mean()),
                    path_err_m=float((prediction.paths - exact_prediction.paths[rolled]).norm(dim=-1).max()),
                    cpu_ms=cpu * 1e3, exact_cpu_ms=exact_cpu * 1e3, in_view=world.num_humans))
        rows += [dict(world=scenario, N=n, humans="learned" if learned else "orca", config=name, snapshots=len(r),
                      **{k: float(np.nanmean([x[k] for x in r])) for k in r[0]}) for name, r in per_config.items()]
    return rows


def replace_crowd(planner: ActivePlanner, model, metadata, grid, scenario: str, config: RolloutConfig,
                  finalists: int) -> ActivePlanner:
    crowd = make_learned_crowd(model, metadata, torch.as_tensor(grid), make_scenario(scenario), config)
    return ActivePlanner(dataclasses.replace(planner.config, finalists=finalists), planner.cost_config,
                         planner.comfort.config, planner.scenario, crowd)


def quality_rows(model, metadata, quick: bool, seeds: int) -> list[dict[str, Any]]:
    """PE and BE after a closed loop with learned-model humans (the paper's setting), per K, K_f, mode and w_active."""
    steps = 150 if quick else 300
    default = PlannerConfig().finalists
    runs = [(k, default, "active", "argmin", 1.0) for k in (16, 32, 64, 128)]
    runs += [(64, 0, "active", "argmin", 1.0), (64, default, "inactive", "argmin", 1.0),
             (64, default, "active", "mppi", 1.0), (64, default, "active", "argmin", 3.0)]
    rows = []
    for k, finalists, mode, selection, w_active in runs:
        pes, bes, seen_counts, cpus = [], [], [], []
        for seed in range(seeds):
            config = PlannerConfig(num_samples=k, finalists=finalists if finalists < k else 0, mode=mode,
                                   selection=selection, seed=seed)
            loop = Loop("room", 30, model, metadata, config, RolloutConfig(), seed=seed, learned_humans=True,
                        costs=CostConfig(w_active=w_active))
            for _ in range(steps):
                _, _, cpu = loop.step()
                cpus.append(cpu)
            snapshot = loop.estimator.tracks.snapshot()
            seen = snapshot.num_updates > 0
            log_b = torch.as_tensor(snapshot.log_beliefs[seen])
            expected = belief.expected_personality(log_b, loop.estimator.grid).numpy()
            truth = np.array([loop.sim.humans[int(i)].expression.pen_expressed for i in snapshot.ids[seen]])
            pes.append(float(prediction_error(expected, truth).mean()))
            bes.append(float(belief.entropy(log_b).mean()))
            seen_counts.append(int(seen.sum()))
        rows.append(dict(world="room", N=30, K=k, K_f=config.finalists or k, mode=mode, w_active=w_active,
                         selection=selection, steps=steps, seeds=seeds, PE=float(np.mean(pes)), BE=float(np.mean(bes)),
                         seen=float(np.mean(seen_counts)), cpu_p50_ms=float(np.median(cpus) * 1e3)))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps and snapshots")
    parser.add_argument("--sections", default="latency,candidates,accuracy,quality")
    parser.add_argument("--seeds", type=int, default=2, help="closed-loop seeds of the quality section")
    args = parser.parse_args()
    torch.set_num_threads(1)
    model, metadata, model_label = shipped()
    sections = args.sections.split(",")
    load_before = os.getloadavg()
    started = time.perf_counter()
    print(f"model: {model_label}; one torch thread; load average {load_before[0]:.2f}")
    results: dict[str, tuple[list[dict[str, Any]], dict[str, Any]]] = {}
    builders = {"latency": lambda: latency_rows(model, metadata, args.quick),
                "candidates": lambda: candidate_rows(model, metadata, args.quick),
                "accuracy": lambda: accuracy_rows(model, metadata, args.quick),
                "quality": lambda: quality_rows(model, metadata, args.quick, args.seeds)}
    for section in sections:
        section_rows = builders[section]()
        print(f"\n== {section}")
        print_table([{"section": section, **row} for row in section_rows])
        results[section] = (section_rows, dict(model=model_label, quick=args.quick, load_average_before=load_before,
                                                load_average_after=os.getloadavg(),
                                                duration_s=time.perf_counter() - started))
    meta = dict(torch_threads=1, horizon_steps=PlannerConfig().horizon_steps, default_K=PlannerConfig().num_samples,
                rollout_defaults=RolloutConfig().__dict__)
    path = write_sections("planner", results, meta)
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
