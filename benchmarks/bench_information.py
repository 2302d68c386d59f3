"""Information benchmark: what the planner's information term is worth for probing a person,
against passing by, and whether it prefers a stranger to a familiar person.

    python benchmarks/bench_information.py [--sections approach,stranger] [--model FILE]

approach: one person walks through the middle of the room at 1.3 m/s, and straight robot
candidates (head-on, crossing, overtaking, standing in the path; 0.5-1.5 m/s) pass it at
closest approaches from 0 to 12 m. For each (candidate, person) pair the rollout gives the
expected information gain I(phi; predicted actions) (the default C_active) and the plug-in
entropy drop (the paper's); the rows are their means per closest-approach bin, for a
stranger (uniform belief) and for the belief after a few seconds of free walking.
stranger: two people at mirror-image places, one with a uniform belief and one already
known; two mirror-image candidates approach one or the other, and the rows say which the
information term prefers.
Candidates whose closest approach is a contact (< 2 r) are kept in the table (they show what
the term alone would want) but C_coll forbids them in the planner.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

import numpy as np
import torch
from _common import print_table, write_sections
from active_planner.rollout import INFORMATION_BOUNDS, CrowdWorld, RolloutConfig, make_learned_crowd
from bench_planner import shipped
from personality_estimator import belief
from personality_estimator.estimator import EstimatorConfig, make_grid
from personality_estimator.scenarios import make_scenario
from personality_estimator.units import COLLISION_DISTANCE_M, DT_S, T_H, T_R

BINS_M = (0.0, 0.9, 1.8, 3.0, 6.0, 12.0)
HUMAN_SPEED_MPS = 1.3


def walker(start: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """(T_H+1, 2) history of someone who walked at `velocity` to `start`."""
    return start + (np.arange(T_H + 1) - T_H)[:, None] * DT_S * velocity


def straight_paths(starts: np.ndarray, velocities: np.ndarray, steps: int) -> torch.Tensor:
    """(K, T+1, 2) straight robot candidates."""
    times = np.arange(steps + 1)[None, :, None] * DT_S
    return torch.as_tensor(starts[:, None] + times * velocities[:, None], dtype=torch.float64)


def approach_candidates(steps: int) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Robot starts, velocities and geometry names around a person at the origin walking +x."""
    starts, velocities, kinds = [], [], []
    horizon_s = steps * DT_S
    for speed in (0.5, 1.0, 1.5):
        for offset in (0.0, 0.3, 0.6, 0.9, 1.2, 1.8, 2.4, 3.0, 4.5, 6.0, 8.0, 10.0):
            for side in (1.0, -1.0):
                # head-on: the robot walks -x on a line `offset` to the side, meeting mid-horizon
                meet_x = HUMAN_SPEED_MPS * horizon_s / 2
                starts.append([meet_x + speed * horizon_s / 2, side * offset])
                velocities.append([-speed, 0.0])
                kinds.append("head-on")
                # crossing: the robot walks across the person's path `offset` ahead of where it will be
                starts.append([meet_x + offset, -side * speed * horizon_s / 2])
                velocities.append([0.0, side * speed])
                kinds.append("crossing")
                # overtaking / following from behind on a parallel line
                starts.append([-3.0, side * offset])
                velocities.append([HUMAN_SPEED_MPS + speed * 0.5, 0.0])
                kinds.append("overtaking")
        for ahead in (1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 9.0, 12.0):
            starts.append([ahead, 0.0])             # standing in the person's path
            velocities.append([0.0, 0.0])
            kinds.append("standing in path")
    return np.array(starts, dtype=float), np.array(velocities, dtype=float), kinds


def crowd_for(model, metadata, grid: np.ndarray):
    return make_learned_crowd(model, metadata, torch.as_tensor(grid), make_scenario("room"), RolloutConfig())


def walked_belief(crowd, grid: np.ndarray, steps: int) -> torch.Tensor:
    """The belief (1, M) about the lone walker after `steps` of the rollout's own updates (robot far away)."""
    log_b = belief.uniform(1, len(grid))
    hist = walker(np.zeros(2), np.array([HUMAN_SPEED_MPS, 0.0]))
    far = np.full((T_H + 1, 1, 2), 100.0)
    world = CrowdWorld(torch.as_tensor(np.concatenate([hist[:, None], far], axis=1), dtype=torch.float32),
                       torch.tensor([[HUMAN_SPEED_MPS, 0.0], [0.0, 0.0]], dtype=torch.float32), log_b)
    paths = torch.full((1, steps + 1, 2), 100.0, dtype=torch.float64)
    return crowd.predict(world, paths).tentative_log_beliefs[0]


def approach_rows(model, metadata, grid: np.ndarray) -> list[dict[str, Any]]:
    crowd = crowd_for(model, metadata, grid)
    steps = T_R
    starts, velocities, kinds = approach_candidates(steps)
    paths = straight_paths(starts, velocities, steps)
    rows = []
    for label, log_b in (("stranger (uniform)", belief.uniform(1, len(grid))),
                         ("after 10 s of walking", walked_belief(crowd, grid, 40))):
        hist = walker(np.zeros(2), np.array([HUMAN_SPEED_MPS, 0.0]))
        informations, plugins, closest = [], [], []
        for start, velocity, path in zip(starts, velocities, paths):
            robot_hist = walker(start, velocity)
            world = CrowdWorld(torch.as_tensor(np.stack([hist, robot_hist], axis=1), dtype=torch.float32),
                               torch.as_tensor(np.stack([[HUMAN_SPEED_MPS, 0.0], velocity]), dtype=torch.float32),
                               log_b)
            prediction = crowd.predict(world, path[None])
            informations.append(float(prediction.expected_information[0, 0]))
            plugins.append(float(belief.entropy(log_b)[0] - belief.entropy(prediction.tentative_log_beliefs[0])[0]))
            closest.append(float((path[1:] - prediction.paths[0, 1:, 0].double()).norm(dim=-1).min()))
        informations, plugins, closest = map(np.array, (informations, plugins, closest))
        kinds_arr = np.array(kinds)
        entropy_now = float(belief.entropy(log_b)[0])
        for low, high in zip(BINS_M[:-1], BINS_M[1:]):
            for kind in ("all", *sorted(set(kinds))):
                inside = (closest >= low) & (closest < high) & (closest >= COLLISION_DISTANCE_M if low == 0 else True)
                if kind != "all":
                    inside &= kinds_arr == kind
                if not inside.any():
                    continue
                rows.append(dict(belief=label, entropy_nats=entropy_now, closest_m=f"{low:.1f}-{high:.1f}",
                                 geometry=kind, candidates=int(inside.sum()),
                                 expected_nats=float(informations[inside].mean()),
                                 expected_max_nats=float(informations[inside].max()),
                                 plugin_nats=float(plugins[inside].mean())))
        contact = closest < COLLISION_DISTANCE_M
        if contact.any():
            rows.append(dict(belief=label, entropy_nats=entropy_now, closest_m=f"contact (<{COLLISION_DISTANCE_M:.1f})",
                             geometry="all", candidates=int(contact.sum()),
                             expected_nats=float(informations[contact].mean()),
                             expected_max_nats=float(informations[contact].max()),
                             plugin_nats=float(plugins[contact].mean())))
        far = (closest >= 6.0) & (closest < 12.0)
        probe = (closest >= COLLISION_DISTANCE_M) & (closest < 1.8)
        rows.append(dict(belief=label, entropy_nats=entropy_now, closest_m="ratio 0.6-1.8 / 6-12", geometry="all",
                         candidates=int(probe.sum() + far.sum()),
                         expected_nats=float(informations[probe].mean() / informations[far].mean()),
                         expected_max_nats=float(informations[probe].max() / informations[far].mean()),
                         plugin_nats=float(plugins[probe].mean() / max(plugins[far].mean(), 1e-12))))
    return rows


def orca_rows(model, metadata, grid: np.ndarray) -> list[dict[str, Any]]:
    """The ground truth in the same geometries: ORCA humans of each of the M personalities, each in
    its own lane with its own copy of the robot, starting at 1.3 m/s toward +x. Two ways:
    'own paths' (each personality walks its own path: what a tracker would see) and 'one-step'
    (at every step all M personalities' next velocities from one shared state, that of the
    stranger's expected personality: what the rollout asks the model). The divergence between
    two personalities is the planner's likelihood of one's velocities under the other's, summed
    over the horizon; the value is the expected information for a stranger (uniform belief)."""
    from crowd_sim_node.orca import AgentArrays, Obstacles, orca_velocities
    from personality_estimator import personality
    from personality_estimator.likelihood import pairwise_divergence

    crowd = crowd_for(model, metadata, grid)
    m, steps = len(grid), T_R
    expressions = [personality.express(pen) for pen in (*grid, grid.mean(axis=0))]    # the last: phi_hat
    params = np.array([e.parameters for e in expressions])
    lanes = np.arange(m + 1)[:, None] * np.array([0.0, 1000.0])            # far apart: nobody meets another lane
    count = m + 1
    agents = AgentArrays(radius_m=np.append(params[:, 3], np.full(count, 0.3)),
                         max_speed_mps=np.append(params[:, 4] * 1.25, np.full(count, 1.5)),
                         neighbor_dist_m=np.append(params[:, 0], np.zeros(count)),
                         max_neighbors=np.array([e.max_neighbors for e in expressions] + [0] * count, dtype=np.int64),
                         time_horizon_s=np.append(params[:, 2], np.ones(count)),
                         time_horizon_obst_s=np.full(2 * count, 2.0),
                         active=np.append(np.ones(count, dtype=bool), np.zeros(count, dtype=bool)))
    pref = np.stack([params[:, 4], np.zeros(count)], axis=1)
    starts, velocities, _ = approach_candidates(steps)
    log_b = belief.uniform(1, m)
    bound = INFORMATION_BOUNDS[crowd.config.information_bound]
    results: dict[str, list[tuple[float, float]]] = {"own paths": [], "one-step": []}
    for start, velocity in zip(starts, velocities):
        positions = np.concatenate([lanes, lanes + start])
        current = np.concatenate([np.tile([HUMAN_SPEED_MPS, 0.0], (count, 1)), np.repeat(velocity[None], count, axis=0)])
        own, shared, gaps = [], [], []
        for _ in range(steps):
            new = orca_velocities(positions, current, np.concatenate([pref, current[count:]]), agents, Obstacles.empty(), DT_S)
            own.append(new[:m])
            # every personality from phi_hat's state: its position relative to the robot and its velocity
            relative = positions[m] - positions[count + m]
            shared_positions = np.concatenate([lanes + relative, lanes])        # robots at each lane's origin
            shared_current = np.concatenate([np.repeat(current[m][None], count, axis=0), current[count:]])
            shared.append(orca_velocities(shared_positions, shared_current,
                                          np.concatenate([pref, current[count:]]), agents, Obstacles.empty(), DT_S)[:m])
            positions = positions + new * DT_S
            current = new
            gaps.append(np.linalg.norm(positions[m] - positions[count + m]))
        for name, actions in (("own paths", own), ("one-step", shared)):
            predicted = torch.as_tensor(np.stack(actions), dtype=torch.float32)                   # (T, M, 2)
            divergence = pairwise_divergence(crowd.config.likelihood, predicted, crowd.scales).sum(dim=0)
            value = float(belief.expected_information(log_b, bound * divergence.double()[None])[0])
            results[name].append((value, float(min(gaps))))
    rows = []
    for name, pairs in results.items():
        informations, closest = (np.array(v) for v in zip(*pairs))
        for low, high in zip(BINS_M[:-1], BINS_M[1:]):
            inside = (closest >= max(low, COLLISION_DISTANCE_M)) & (closest < high)
            if inside.any():
                rows.append(dict(humans=f"orca, {name}", closest_m=f"{low:.1f}-{high:.1f}", candidates=int(inside.sum()),
                                 expected_nats=float(informations[inside].mean()),
                                 expected_max_nats=float(informations[inside].max())))
        probe = (closest >= COLLISION_DISTANCE_M) & (closest < 1.8)
        far = (closest >= 6.0) & (closest < 12.0)
        rows.append(dict(humans=f"orca, {name}", closest_m="ratio 0.6-1.8 / 6-12", candidates=int(probe.sum() + far.sum()),
                         expected_nats=float(informations[probe].mean() / informations[far].mean()),
                         expected_max_nats=float(informations[probe].max() / informations[far].mean())))
    return rows


def spread_rows(model, metadata, grid: np.ndarray) -> list[dict[str, Any]]:
    """In realistic states: a room of 20 ORCA humans and the training set's probing robot. At
    every 4th step, for each person within d_H of the robot, ORCA's next velocity for each of the
    M personalities in the same state (`dataset.counterfactual_velocities`) against the model's
    M predictions from the same inputs; the one-step expected information of a stranger from
    each, by the robot's distance and bearing (ahead: within 45 degrees of the person's heading)."""
    from crowd_tools.dataset import ProbingRobot, counterfactual_velocities
    from crowd_sim_node.simulation import SimConfig, Simulation
    from personality_estimator import personality
    from personality_estimator.features import build_features, estimate_heading, facing_yaw, to_ego
    from personality_estimator.likelihood import pairwise_divergence

    crowd = crowd_for(model, metadata, grid)
    expressions = [personality.express(pen) for pen in grid]
    parameters = np.array([e.parameters for e in expressions])
    max_neighbors = np.array([e.max_neighbors for e in expressions])
    bound = INFORMATION_BOUNDS[crowd.config.information_bound]
    samples: list[tuple[float, bool, float, float]] = []
    for seed in range(3):
        sim = Simulation(SimConfig(scenario="room", num_humans=20, seed=seed))
        robot = ProbingRobot(sim, np.random.default_rng(seed))
        for step in range(240):
            if step > T_H and step % 4 == 0:
                offset = sim.positions[:-1] - sim.robot_position
                near = np.flatnonzero(np.linalg.norm(offset, axis=1) < 6.0)
                if len(near):
                    headings = estimate_heading(sim.history[:, near], fallback=sim.goal_headings()[near])
                    all_headings = sim.goal_headings()
                    all_headings[near] = headings
                    yaw = facing_yaw(sim.velocities[near], headings)
                    features = build_features(sim.history, sim.velocities, all_headings, near, sim.agent_rays(near, yaw))
                    truth = np.stack([counterfactual_velocities(sim, near, np.repeat(parameters[j][None], len(near), 0),
                                                                np.full(len(near), max_neighbors[j]))
                                      for j in range(len(grid))], axis=1)                  # (S, M, 2) map frame
                    with torch.inference_mode():
                        _, predicted = model.predict_all(features, torch.as_tensor(grid, dtype=torch.float32))
                    truth_ego = to_ego(truth.reshape(-1, 2), np.repeat(features.facing_yaw.astype(float), len(grid)))
                    log_b = belief.uniform(len(near), len(grid))
                    for name, actions in (("orca", torch.as_tensor(truth_ego.reshape(len(near), len(grid), 2),
                                                                   dtype=torch.float32)), ("model", predicted)):
                        divergence = pairwise_divergence(crowd.config.likelihood, actions, crowd.scales).double()
                        information = belief.expected_information(log_b, bound * divergence).numpy()
                        for row, person in enumerate(near):
                            distance = float(np.linalg.norm(offset[person]))
                            bearing = math.atan2(-offset[person, 1], -offset[person, 0]) - float(yaw[row])
                            ahead = abs(math.atan2(math.sin(bearing), math.cos(bearing))) < math.pi / 4
                            samples.append((distance, ahead, float(information[row]), 0.0 if name == "orca" else 1.0))
            sim.step(robot.command(), 0.0)
    data = np.array(samples)
    rows = []
    for low, high in ((0.6, 1.2), (1.2, 1.8), (1.8, 3.0), (3.0, 6.0)):
        for ahead in (True, False):
            inside = (data[:, 0] >= low) & (data[:, 0] < high) & (data[:, 1] == ahead)
            orca, learned = inside & (data[:, 3] == 0), inside & (data[:, 3] == 1)
            if orca.any():
                rows.append(dict(robot_m=f"{low:.1f}-{high:.1f}", robot_bearing="ahead" if ahead else "side/behind",
                                 samples=int(orca.sum()), orca_nats=float(data[orca, 2].mean()),
                                 model_nats=float(data[learned, 2].mean()),
                                 model_over_orca=float(data[learned, 2].mean() / data[orca, 2].mean())))
    return rows


def stranger_rows(model, metadata, grid: np.ndarray) -> list[dict[str, Any]]:
    """Two walkers mirror-imaged about the robot's line; the robot can swing toward either."""
    crowd = crowd_for(model, metadata, grid)
    m = len(grid)
    known = torch.full((1, m), -30.0, dtype=torch.float64)
    known[0, m // 2] = 0.0
    known = known - torch.logsumexp(known, dim=-1, keepdim=True)
    rows = []
    for upper_label, upper_belief, lower_belief in (("stranger above", belief.uniform(1, m), known),
                                                    ("stranger below", known, belief.uniform(1, m))):
        # people at (4, +-3) walking toward -x; the robot at the origin walking +x
        hist = np.stack([walker(np.array([4.0, 3.0]), np.array([-1.0, 0.0])),
                         walker(np.array([4.0, -3.0]), np.array([-1.0, 0.0])),
                         walker(np.zeros(2), np.array([1.0, 0.0]))], axis=1)
        world = CrowdWorld(torch.as_tensor(hist, dtype=torch.float32),
                           torch.tensor([[-1.0, 0.0], [-1.0, 0.0], [1.0, 0.0]]),
                           torch.cat([upper_belief, lower_belief]))
        velocities = np.array([[1.0, 0.9], [1.0, -0.9], [1.3, 0.0]])
        paths = straight_paths(np.zeros((3, 2)), velocities, T_R)
        prediction = crowd.predict(world, paths)
        information = prediction.expected_information
        plugin = belief.entropy(world.log_beliefs)[None] - belief.entropy(prediction.tentative_log_beliefs)
        for row, name in enumerate(("toward the upper person", "toward the lower person", "straight on")):
            rows.append(dict(case=upper_label, candidate=name,
                             expected_upper_nats=float(information[row, 0]), expected_lower_nats=float(information[row, 1]),
                             c_active_expected=-float(information[row].sum()), c_active_plugin=-float(plugin[row].sum())))
        toward_stranger = 0 if upper_label == "stranger above" else 1
        rows.append(dict(case=upper_label, candidate="prefers (lowest C_active)",
                         expected_upper_nats=math.nan, expected_lower_nats=math.nan,
                         c_active_expected=float(int(torch.argmax(information.sum(dim=-1))) == toward_stranger),
                         c_active_plugin=float(int(torch.argmax(plugin.sum(dim=-1))) == toward_stranger)))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sections", default="approach,orca,spread,stranger")
    parser.add_argument("--model", default=None, help="behaviour-model file (default: the shipped one)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    model, metadata, model_label = shipped(args.model)
    grid, _ = make_grid(EstimatorConfig())
    builders = {"approach": approach_rows, "orca": orca_rows, "spread": spread_rows, "stranger": stranger_rows}
    results: dict[str, tuple[list[dict[str, Any]], dict[str, Any]]] = {}
    for section in args.sections.split(","):
        section_rows = builders[section](model, metadata, grid)
        print(f"\n== {section}")
        print_table([{"section": section, **row} for row in section_rows])
        results[section] = (section_rows, {})
    path = write_sections("information", results, dict(model=model_label, rollout=RolloutConfig().__dict__,
                                                      grid_size=len(grid), human_speed_mps=HUMAN_SPEED_MPS))
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
