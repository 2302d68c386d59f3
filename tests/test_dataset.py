"""The training-set generator: counterfactual labels are ORCA's own answer, the probing robot
goes to people, and the options keep the plain set as it was."""

import dataclasses

import numpy as np
import pytest
from crowd_tools.dataset import (DatasetConfig, NoisyOrcaMotion, ProbingRobot, choose_subjects,
                                 counterfactual_velocities, generate)
from crowd_tools.errors import CrowdToolsError
from crowd_sim_node.simulation import SimConfig, Simulation
from personality_estimator import personality


def own_parameters(sim: Simulation, subjects: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    expressions = [sim.humans[int(i)].expression for i in subjects]
    return np.array([e.parameters for e in expressions]), np.array([e.max_neighbors for e in expressions])


def test_counterfactual_with_the_own_personality_is_the_next_velocity() -> None:
    sim = Simulation(SimConfig(scenario="room", num_humans=12, seed=4, pref_velocity_jitter_mps=0.0))
    for _ in range(20):
        sim.step(np.array([0.6, 0.0]), 0.0)
    subjects = np.arange(12)
    predicted = counterfactual_velocities(sim, subjects, *own_parameters(sim, subjects))
    positions = sim.positions.copy()
    sim.step(np.array([0.6, 0.0]), 0.0)
    np.testing.assert_allclose(predicted, sim.velocities[:12], atol=1e-6)
    np.testing.assert_allclose(sim.positions[:12], positions[:12] + predicted * sim.config.dt_s, atol=1e-6)


def test_counterfactual_changes_only_with_the_personality() -> None:
    sim = Simulation(SimConfig(scenario="room", num_humans=6, seed=5))
    for _ in range(10):
        sim.step(np.zeros(2), 0.0)
    before = (sim.positions.copy(), sim.velocities.copy(), sim.rng.bit_generator.state)
    slow, fast = (personality.express(np.array(pen)) for pen in ([-0.4, -0.4, 0.4], [0.4, 0.4, -0.4]))
    speeds = []
    for expression in (slow, fast):
        velocity = counterfactual_velocities(sim, np.array([2]), expression.parameters[None],
                                             np.array([expression.max_neighbors]))
        speeds.append(float(np.linalg.norm(velocity)))
    assert speeds[1] > speeds[0] + 0.1                 # a faster preferred speed shows at once
    np.testing.assert_array_equal(sim.positions, before[0])   # the simulation is untouched
    np.testing.assert_array_equal(sim.velocities, before[1])
    assert sim.rng.bit_generator.state == before[2]


def test_probing_robot_goes_to_a_person() -> None:
    sim = Simulation(SimConfig(scenario="room", num_humans=3, seed=1))
    robot = ProbingRobot(sim, np.random.default_rng(0))
    closest = []
    for _ in range(120):
        sim.step(robot.command(), 0.0)
        closest.append(float(np.linalg.norm(sim.positions[:3] - sim.robot_position, axis=1).min()))
    assert min(closest) < 2.5 < closest[0]


def test_near_robot_subjects_come_first() -> None:
    sim = Simulation(SimConfig(scenario="room", num_humans=30, seed=2))
    near = np.flatnonzero(np.linalg.norm(sim.positions[:30] - sim.robot_position, axis=1) < 6.0)
    chosen = choose_subjects(sim, max(len(near), 1), True, np.random.default_rng(0))
    assert set(near) <= set(chosen.tolist())


def test_counterfactuals_add_labels_for_the_same_inputs() -> None:
    config = DatasetConfig(episodes=1, steps_per_episode=20, max_humans=4, seed=7, counterfactuals=2)
    augmented = generate(config, progress=False)
    inputs = np.concatenate([augmented.state, augmented.neighbours.reshape(len(augmented), -1)], axis=1)
    _, index, counts = np.unique(inputs, axis=0, return_inverse=True, return_counts=True)
    assert set(counts.tolist()) == {3}                  # every input: its own label and two others
    for group in range(3):
        rows = np.flatnonzero(index.ravel() == group)
        assert len(np.unique(augmented.phi[rows], axis=0)) == 3
    with pytest.raises(CrowdToolsError, match="counterfactuals"):
        DatasetConfig(counterfactuals=-1).validate()


def test_noisy_episodes_walk_a_noisy_heading_and_keep_the_intended_label() -> None:
    rng = np.random.default_rng(3)
    motion = NoisyOrcaMotion(np.pi / 6, rng)
    sim = Simulation(SimConfig(scenario="room", num_humans=8, seed=6, pref_velocity_jitter_mps=0.0), motion)
    turned, kept = [], []
    for _ in range(40):
        sim.step(np.zeros(2), 0.0)
        walked, intended = sim.velocities[:8], motion.intended
        moving = np.linalg.norm(intended, axis=1) > 0.2
        cos = (walked * intended).sum(1) / np.maximum(np.linalg.norm(walked, axis=1) * np.linalg.norm(intended, axis=1), 1e-9)
        turned += np.degrees(np.arccos(np.clip(cos[moving], -1, 1))).tolist()
        kept += (np.linalg.norm(walked, axis=1) - np.linalg.norm(intended, axis=1))[moving].tolist()
    assert 15 < np.median(turned) < 30                 # median |N(0, 30 deg)| is 20 deg
    np.testing.assert_allclose(kept, 0.0, atol=1e-9)   # a rotation: the chosen speed is walked
    config = DatasetConfig(episodes=1, steps_per_episode=20, max_humans=4, seed=7, heading_noise_share=1.0)
    noisy = generate(config, progress=False)
    plain = generate(dataclasses.replace(config, heading_noise_share=0.0), progress=False)
    assert len(noisy) == len(plain) and not np.allclose(noisy.state, plain.state)
    with pytest.raises(CrowdToolsError, match="heading_noise_share"):
        DatasetConfig(heading_noise_share=1.5).validate()


def test_a_walkers_set_holds_slow_walkers_and_standing_people() -> None:
    config = DatasetConfig(episodes=2, steps_per_episode=120, min_humans=8, max_humans=8, seed=3, scenarios=("room",),
                           personality_space="walkers", stop_rate_per_min=4.0)
    data = generate(config, progress=False)
    walkers = personality.parameter_space("walkers")
    preferred = np.array([walkers.express(pen).parameters[4] for pen in np.unique(data.phi, axis=0)])
    assert preferred.min() < 1.1                    # below the paper's box (1.2 m/s)
    speed = np.linalg.norm(data.target_velocity_ego, axis=1)
    assert 0.05 < np.mean(speed < 0.05) < 0.6       # people standing, not everybody
    assert data.metadata["config"]["personality_space"] == "walkers"
    with pytest.raises(CrowdToolsError, match="personality_space"):
        generate(dataclasses.replace(config, personality_space="martian"), progress=False)
    with pytest.raises(CrowdToolsError, match="stop_rate_per_min"):
        generate(dataclasses.replace(config, stop_rate_per_min=float("nan")), progress=False)


def label_spread(data) -> float:
    """Mean distance between the labels (own, counterfactual) that share their inputs."""
    inputs = np.concatenate([data.state, data.neighbours.reshape(len(data), -1)], axis=1)
    _, index = np.unique(inputs, axis=0, return_inverse=True)
    index = index.ravel()
    spreads = [np.linalg.norm(np.diff(data.target_velocity_ego[index == g], axis=0), axis=1).mean()
               for g in np.unique(index) if (index == g).sum() > 1]
    return float(np.mean(spreads))


def test_with_inertia_the_labels_move_part_of_the_way_and_the_inputs_keep_the_speed() -> None:
    config = DatasetConfig(episodes=2, steps_per_episode=40, min_humans=6, max_humans=6, seed=2, scenarios=("room",),
                           inertia_s=0.5, own_speed=True, counterfactuals=1)
    inert = generate(config, progress=False)
    assert np.linalg.norm(inert.state[:, :2], axis=1).max() > 0.5     # the own velocity, not its direction
    instant = generate(dataclasses.replace(config, inertia_s=0.0), progress=False)
    # another personality's label starts from the same velocity: with inertia it gets only part of the way
    gain = 1.0 - np.exp(-0.25 / 0.5)
    assert label_spread(inert) < 0.7 * label_spread(instant)
    assert label_spread(inert) > 0.5 * gain * label_spread(instant)
