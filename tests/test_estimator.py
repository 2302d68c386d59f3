"""The estimator core: bad input never corrupts a belief, tracks come and go, beliefs converge."""

import math

import numpy as np
import pytest
import torch
from crowd_sim_node.motion import make_motion_model
from crowd_sim_node.simulation import SimConfig, Simulation
from personality_estimator import personality
from personality_estimator.errors import ConfigError, EstimatorError, ModelLoadError
from personality_estimator.estimator import (EstimatorConfig, Observation, PersonalityEstimator, category_shares,
                                             crowd_level_rule,
                                             crowd_proportions, likelihood_scales)
from personality_estimator.model import BehaviourModel, ModelConfig
from personality_estimator.units import T_H


@pytest.fixture()
def tiny_estimator():
    torch.manual_seed(0)
    model = BehaviourModel(ModelConfig(state_hidden=8, ray_channels=2, ray_code_size=8, neighbour_hidden=8,
                                       latent_size=8, head_hidden=8, filter_hidden=8))
    return PersonalityEstimator(EstimatorConfig(num_personalities=5, likelihood="gaussian", sigma_mps=0.3), model=model,
                                metadata={})


def observe(sim: Simulation, ids=None) -> Observation:
    ids = np.arange(sim.num_humans) if ids is None else np.asarray(ids)
    return Observation(sim.time_s, ids, sim.positions[ids].copy(), sim.velocities[ids].copy(),
                       sim.robot_position.copy(), sim.velocities[-1].copy())


def walk(sim: Simulation, estimator: PersonalityEstimator, steps: int, ids=None):
    report = None
    for _ in range(steps):
        sim.step(np.zeros(2), 0.0)
        report = estimator.update(observe(sim, ids))
    return report


def test_beliefs_are_normalised_and_entropy_starts_at_log_m(tiny_estimator):
    sim = Simulation(SimConfig(num_humans=6, seed=1))
    first = tiny_estimator.update(observe(sim))
    np.testing.assert_allclose(first.entropy_nats, math.log(5))
    assert not first.scored.any()  # nothing predicted yet: nothing scored
    report = walk(sim, tiny_estimator, 10)
    np.testing.assert_allclose(report.probabilities.sum(axis=1), 1.0, atol=1e-9)
    # 11 updates: the first has nothing to compare, the next T_H a history padded as if standing
    assert np.all(report.entropy_nats < math.log(5)) and np.all(report.num_updates == 10 - T_H)
    np.testing.assert_allclose(report.expected_pen, report.probabilities @ tiny_estimator.grid, atol=1e-9)


@pytest.mark.parametrize("corrupt,match", [
    (lambda o: Observation(o.stamp_s, o.ids, o.positions * np.nan, o.velocities, o.robot_position, o.robot_velocity), "NaN"),
    (lambda o: Observation(o.stamp_s, o.ids, o.positions, o.velocities * np.inf, o.robot_position, o.robot_velocity), "NaN or inf"),
    (lambda o: Observation(o.stamp_s, np.array([0, 0, 1]), o.positions[:3], o.velocities[:3], o.robot_position,
                           o.robot_velocity), "duplicate"),
    (lambda o: Observation(o.stamp_s - 1.0, o.ids, o.positions, o.velocities, o.robot_position, o.robot_velocity), "not after"),
    (lambda o: Observation(o.stamp_s, o.ids, o.positions[:, :1], o.velocities, o.robot_position, o.robot_velocity), "shape"),
])
def test_bad_input_is_rejected_and_corrupts_no_belief(tiny_estimator, corrupt, match):
    sim = Simulation(SimConfig(num_humans=4, seed=2))
    walk(sim, tiny_estimator, T_H + 1)
    before = tiny_estimator.tracks.snapshot()
    sim.step(np.zeros(2), 0.0)
    with pytest.raises(EstimatorError, match=match):
        tiny_estimator.update(corrupt(observe(sim)))
    after = tiny_estimator.tracks.snapshot()
    np.testing.assert_array_equal(before.log_beliefs, after.log_beliefs)
    # and the next good message is scored as usual
    assert tiny_estimator.update(observe(sim)).scored.all()


def test_empty_message_is_an_empty_report(tiny_estimator):
    sim = Simulation(SimConfig(num_humans=3, seed=2))
    walk(sim, tiny_estimator, 3)
    empty = tiny_estimator.update(Observation(sim.time_s + 0.25, np.zeros(0, dtype=np.int64), np.zeros((0, 2)),
                                              np.zeros((0, 2))))
    assert len(empty.ids) == 0 and empty.probabilities.shape == (0, 5)
    assert len(tiny_estimator.tracks) == 3  # kept


def test_a_track_that_vanishes_keeps_its_belief_and_restarts_its_history(tiny_estimator):
    sim = Simulation(SimConfig(num_humans=3, seed=4))
    walk(sim, tiny_estimator, T_H + 4)   # scored on the last 3 steps (first: nothing to compare; T_H: padded)
    kept = tiny_estimator.tracks.log_beliefs([2]).clone()
    walk(sim, tiny_estimator, 4, ids=[0, 1])  # id 2 out of sight
    np.testing.assert_array_equal(tiny_estimator.tracks.log_beliefs([2]), kept)
    back = walk(sim, tiny_estimator, 1)
    assert back.scored.tolist() == [True, True, False]  # no prediction across the gap
    assert back.num_updates.tolist() == [8, 8, 3]
    assert walk(sim, tiny_estimator, T_H).scored.tolist() == [True, True, False]  # its new history is padded
    assert walk(sim, tiny_estimator, 1).scored.all()


def test_forgetting_drops_tracks_unseen_too_long():
    torch.manual_seed(0)
    est = PersonalityEstimator(EstimatorConfig(num_personalities=3, likelihood="gaussian", sigma_mps=0.3,
                                               forget_after_s=1.0),
                               model=BehaviourModel(), metadata={})
    sim = Simulation(SimConfig(num_humans=2, seed=4))
    walk(sim, est, 3)
    walk(sim, est, 6, ids=[0])
    assert 1 not in est.tracks and 0 in est.tracks


def test_crowd_shares_sum_to_one_per_person_and_over_the_crowd():
    grid = personality.representative_grid(9)
    probabilities = np.random.default_rng(0).dirichlet(np.ones(9), size=5)
    np.testing.assert_allclose(category_shares(probabilities, grid).sum(axis=1), 1.0)
    np.testing.assert_allclose(crowd_proportions(probabilities, grid).sum(), 1.0)
    np.testing.assert_allclose(crowd_proportions(np.eye(3), personality.category_grid()), [1 / 3] * 3)
    assert crowd_proportions(np.zeros((0, 9)), grid).tolist() == [0.0, 0.0, 0.0]


def test_missing_or_corrupt_weights_give_a_clear_error(tmp_path):
    with pytest.raises(ModelLoadError, match="not found"):
        PersonalityEstimator(EstimatorConfig(model_path=str(tmp_path / "nothing.pt")))
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"\x00garbage" * 10)
    with pytest.raises(ModelLoadError, match="corrupt"):
        PersonalityEstimator(EstimatorConfig(model_path=str(corrupt)))


def test_robust_likelihood_is_the_default_and_reads_its_scales_from_the_model_file():
    metadata = {"calibration": {"robust_speed_scale_mps": 0.05, "alpha": 12.0, "error_correlation_steps": 8.0}}
    assert EstimatorConfig().likelihood == "robust"
    assert likelihood_scales(EstimatorConfig(), metadata) == {"weight": 0.125, "robust_speed_scale_mps": 0.05,
                                                              "alpha": 12.0}
    assert likelihood_scales(EstimatorConfig(sigma_mps=0.1, alpha=3.0), {})["robust_speed_scale_mps"] == 0.1
    with pytest.raises(ConfigError, match="sigma_mps"):
        likelihood_scales(EstimatorConfig(alpha=3.0), {})


def test_beliefs_converge_to_the_true_personality_when_it_is_in_the_grid():
    """People who move exactly as the model predicts for their grid personality are recognised."""
    est = PersonalityEstimator(EstimatorConfig(grid="categories"))
    rng = np.random.default_rng(3)
    ids = np.arange(9)
    truth = ids % 3
    positions = np.stack([np.linspace(-8, 8, 9), rng.uniform(-8, 8, 9)], axis=1)
    angle = rng.uniform(-np.pi, np.pi, 9)
    velocities = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    for step in range(150):
        report = est.update(Observation(step * 0.25, ids, positions.copy(), velocities.copy(), np.array([0.0, -15.0]),
                                        np.zeros(2)))
        predicted = est.predictions()
        velocities = np.stack([predicted[i][truth[i]] for i in ids])
        positions = positions + velocities * 0.25
    assert np.all(report.probabilities.argmax(axis=1) == truth)
    assert report.entropy_nats.mean() < 0.25  # from ln 3 = 1.10 (the calibrated likelihood is tempered)


def test_learned_model_humans_are_mostly_recognised_despite_heading_noise():
    """The paper's setting: the model drives the humans, with N(0, (pi/6)^2) noise on their heading."""
    config = SimConfig(scenario="room", num_humans=30, crowd="aggressive=1,normal=1,shy=1", motion_model="learned",
                       seed=7)
    sim = Simulation(config, make_motion_model(config))
    est = PersonalityEstimator(EstimatorConfig(grid="categories"))
    report = walk(sim, est, 300)
    truth = np.array([personality.CATEGORY_NAMES.index(h.category) for h in sim.humans])
    accuracy = np.mean(report.probabilities.argmax(axis=1) == truth)
    # 0.67 with the model trained without heading noise, under which these humans slowed to 0.35 m/s
    # (they read their own wavering track as a slow person's); with the goal heading the estimator got
    # 1.00, so what remains is the heading the estimator has to guess from the track
    assert accuracy >= 0.6, f"category accuracy {accuracy:.2f}"
    assert report.entropy_nats.mean() < 0.6 * math.log(3)  # well below the uniform belief


def test_the_crowd_level_rule_infers_over_the_categories_and_counts_only_crowds() -> None:
    config = EstimatorConfig(grid="prior")
    assert crowd_level_rule(config, False, 5) == (config, 0)          # per-person mode: every scored person counts
    private, min_people = crowd_level_rule(config, True, 5)
    assert private.grid == "categories" and min_people == 5
    assert private == EstimatorConfig(**{**config.__dict__, "grid": "categories"})


def test_the_grid_comes_from_the_prior_of_the_space_the_model_was_trained_in(tiny_estimator):
    walkers_metadata = {"dataset_metadata": {"config": {"personality_space": "walkers"}}}
    config = EstimatorConfig(num_personalities=5, likelihood="gaussian", sigma_mps=0.3)
    walkers = PersonalityEstimator(config, model=tiny_estimator.model, metadata=walkers_metadata)
    assert tiny_estimator.space.name == "paper" and walkers.space.name == "walkers"
    np.testing.assert_allclose(walkers.grid, personality.parameter_space("walkers").representative_grid(5, 0))
    assert not np.allclose(walkers.grid, tiny_estimator.grid)
    with pytest.raises(ModelLoadError, match="unknown personality space 'martian'"):
        PersonalityEstimator(config, model=tiny_estimator.model,
                             metadata={"dataset_metadata": {"config": {"personality_space": "martian"}}})


def test_the_shipped_walkers_model_reads_the_own_speed_in_the_walkers_space():
    estimator = PersonalityEstimator(EstimatorConfig(model_path="walkers", scenario="open"))
    assert estimator.model.config.own_speed and estimator.space.name == "walkers"
    sim = Simulation(SimConfig(num_humans=3, seed=1, personality_space="walkers", inertia_s=0.5))
    report = walk(sim, estimator, 12)
    assert np.all(report.num_updates > 0) and np.all(np.isfinite(report.entropy_nats))


def test_an_own_speed_model_takes_the_own_velocity_from_the_track_not_the_tracker():
    torch.manual_seed(0)
    model = BehaviourModel(ModelConfig(state_hidden=8, ray_channels=2, ray_code_size=8, neighbour_hidden=8,
                                       latent_size=8, head_hidden=8, filter_hidden=8, own_speed=True))
    config = EstimatorConfig(num_personalities=5, likelihood="gaussian", sigma_mps=0.3, scenario="open")
    predictions = []
    for reported in (1.0, 2.0):           # a tracker whose velocity estimate is off by a factor
        estimator = PersonalityEstimator(config, model=model, metadata={})
        sim = Simulation(SimConfig(num_humans=3, seed=1))
        for _ in range(8):
            sim.step(np.zeros(2), 0.0)
            obs = observe(sim)
            estimator.update(Observation(obs.stamp_s, obs.ids, obs.positions, obs.velocities * reported,
                                         obs.robot_position, obs.robot_velocity))
        predictions.append(estimator.predictions())
    for key in predictions[0]:
        np.testing.assert_allclose(predictions[0][key], predictions[1][key], atol=1e-6)
