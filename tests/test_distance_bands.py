"""Robot-distance bands: the likelihood widens for a person near the robot, in the estimator and the planner."""

import numpy as np
import pytest
import torch
from crowd_sim_node.simulation import SimConfig, Simulation
from crowd_tools.calibrate import band_statistics, own_errors_by_distance
from personality_estimator.errors import ConfigError, EstimatorError
from personality_estimator.estimator import EstimatorConfig, Observation, PersonalityEstimator
from personality_estimator.likelihood import (RobotDistanceBands, banded_log_likelihood, banded_pairwise_divergence,
                                              named_log_likelihood, pairwise_divergence)
from personality_estimator.model import BehaviourModel, ModelConfig

BANDS = RobotDistanceBands((1.5, 3.0), (4.0, 2.0, 1.0), (3.0, 1.5, 1.0))
SCALES = {"robust_speed_scale_mps": 0.07, "alpha": 20.0, "weight": 0.5}


def test_a_distance_falls_in_the_band_below_its_edge_and_no_robot_is_the_far_band():
    band = BANDS.band(np.array([0.0, 1.49, 1.5, 2.9, 3.0, 50.0, np.nan, np.inf]))
    assert band.tolist() == [0, 0, 1, 1, 2, 2, 2, 2]


def test_a_band_widens_the_speed_scales_and_softens_the_heading_but_keeps_the_weight():
    near = BANDS.scales(SCALES, 0)
    assert near == {"robust_speed_scale_mps": pytest.approx(0.28), "alpha": pytest.approx(20.0 / 3.0), "weight": 0.5}
    assert BANDS.scales(SCALES, 2) == SCALES


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("name", ["robust", "speed_heading", "gaussian", "cosine"])
def test_each_row_is_scored_under_its_own_band_and_no_distances_means_one_scale(name, dtype):
    # one pass with per-row scales gives exactly the numbers of scoring each band's rows alone
    scales = {**SCALES, "sigma_speed_mps": 0.8, "sigma_mps": 0.3}
    generator = torch.Generator().manual_seed(0)
    observed = torch.randn(40, 2, generator=generator, dtype=dtype)
    observed[:3] *= 0.01   # slower than a heading shows
    predicted = torch.randn(40, 4, 2, generator=generator, dtype=dtype)
    distance = np.linspace(0.0, 8.0, 40)
    distance[[5, 9]] = np.nan
    band = BANDS.band(distance)
    banded = banded_log_likelihood(name, observed, predicted, scales, BANDS, distance)
    divergence = banded_pairwise_divergence(name, predicted, scales, BANDS, distance)
    assert banded.dtype == divergence.dtype == dtype
    for b in range(3):
        rows = band == b
        assert torch.equal(banded[rows], named_log_likelihood(name, observed[rows], predicted[rows], BANDS.scales(scales, b)))
        assert torch.equal(divergence[rows], pairwise_divergence(name, predicted[rows], BANDS.scales(scales, b)))
    assert torch.equal(banded_log_likelihood(name, observed, predicted, scales, None, distance),
                       named_log_likelihood(name, observed, predicted, scales))
    if name != "gaussian":   # a band softens the heading and widens the speed: never more divergent
        assert bool((divergence[band == 0] <= pairwise_divergence(name, predicted[band == 0], scales) + 1e-6).all())
    with pytest.raises(EstimatorError, match="one entry per row"):
        banded_log_likelihood(name, observed, predicted, scales, BANDS, distance[:-1])


@pytest.mark.parametrize("entry,match", [
    ({"edges_m": [1.5], "speed_scale_ratio": [2.0], "alpha_ratio": [2.0, 1.0]}, "need 2 ratios"),
    ({"edges_m": [3.0, 1.5], "speed_scale_ratio": [1, 1, 1], "alpha_ratio": [1, 1, 1]}, "ascending"),
    ({"edges_m": [1.5], "speed_scale_ratio": [float("nan"), 1.0], "alpha_ratio": [1.0, 1.0]}, "finite"),
    ({"edges_m": [1.5]}, "malformed"),
])
def test_malformed_bands_are_refused_with_the_reason(entry, match):
    with pytest.raises(EstimatorError, match=match):
        RobotDistanceBands.from_dict(entry)


def test_the_round_trip_through_the_model_file_entry_keeps_the_bands():
    assert RobotDistanceBands.from_dict(BANDS.to_dict()) == BANDS


def estimator(bands: RobotDistanceBands | None, enabled: bool = True) -> PersonalityEstimator:
    torch.manual_seed(0)
    model = BehaviourModel(ModelConfig(state_hidden=8, ray_channels=2, ray_code_size=8, neighbour_hidden=8,
                                       latent_size=8, head_hidden=8, filter_hidden=8))
    calibration = {"robust_speed_scale_mps": 0.07, "alpha": 20.0, "error_correlation_steps": 2.0}
    if bands is not None:
        calibration["robot_distance_bands"] = bands.to_dict()
    return PersonalityEstimator(EstimatorConfig(num_personalities=5, scenario="room", robot_distance_bands=enabled),
                                model=model, metadata={"calibration": calibration})


def entropy_after(est: PersonalityEstimator, robot_offset_m: float | None, steps: int = 25) -> float:
    """The belief's entropy about one ORCA walker after `steps` updates, the robot standing this far off
    their path (None: no robot in the observations)."""
    sim = Simulation(SimConfig(scenario="room", num_humans=1, seed=3))
    report = None
    for _ in range(steps):
        sim.step(np.zeros(2), 0.0)
        robot = None if robot_offset_m is None else sim.positions[0] + np.array([0.0, robot_offset_m])
        report = est.update(Observation(sim.time_s, np.array([0]), sim.positions[:1].copy(), sim.velocities[:1].copy(),
                                        robot, None if robot is None else np.zeros(2)))
    return float(report.entropy_nats[0])


def test_a_person_near_the_robot_moves_the_belief_less_under_the_bands():
    assert entropy_after(estimator(BANDS), 1.0) > entropy_after(estimator(None), 1.0) + 1e-3
    # far from the robot, with no robot, or with the bands switched off: the calibration's own scales
    assert entropy_after(estimator(BANDS), 20.0) == pytest.approx(entropy_after(estimator(None), 20.0))
    assert entropy_after(estimator(BANDS), None) == pytest.approx(entropy_after(estimator(None), None))
    assert entropy_after(estimator(BANDS, enabled=False), 1.0) == pytest.approx(entropy_after(estimator(None), 1.0))


def test_a_model_file_with_malformed_bands_is_a_config_error():
    with pytest.raises(ConfigError, match="robot_distance_bands"):
        torch.manual_seed(0)
        PersonalityEstimator(EstimatorConfig(num_personalities=3, scenario="open"),
                             model=BehaviourModel(ModelConfig(state_hidden=8, ray_channels=2, ray_code_size=8,
                                                              neighbour_hidden=8, latent_size=8, head_hidden=8,
                                                              filter_hidden=8)),
                             metadata={"calibration": {"sigma_mps": 0.2, "alpha": 20.0, "robust_speed_scale_mps": 0.07,
                                                       "robot_distance_bands": {"edges_m": [1.0]}}})


def test_band_statistics_find_the_wider_errors_near_the_robot():
    rng = np.random.default_rng(0)
    distance = rng.uniform(0.0, 12.0, 20000)
    near = distance < 3.0
    speed_error = rng.standard_cauchy(len(distance)) * np.where(near, 0.3, 0.1)
    cosine_loss = rng.exponential(np.where(near, 0.1, 0.02))
    rows = band_statistics(np.column_stack([distance, speed_error, cosine_loss, np.full(len(distance), 1.0)]))
    assert [row["robot_m"] for row in rows] == ["0-1.5", "1.5-3", "3-6", "6-inf"]
    for row in rows[:2]:
        assert row["speed_scale_ratio"] == pytest.approx(3.0, rel=0.15)
        assert row["alpha_ratio"] == pytest.approx(5.0, rel=0.15)
    assert rows[2]["speed_scale_ratio"] == pytest.approx(1.0, rel=0.15)
    assert rows[3]["speed_scale_ratio"] == 1.0 and rows[3]["alpha_ratio"] == 1.0


def test_errors_by_wall_distance_measure_from_the_nearest_wall():
    model = BehaviourModel(ModelConfig(state_hidden=8, ray_channels=2, ray_code_size=8, neighbour_hidden=8,
                                       latent_size=8, head_hidden=8, filter_hidden=8))
    samples = {}
    for to in ("robot", "wall"):
        sim = Simulation(SimConfig(scenario="room", num_humans=6, seed=3))
        samples[to] = own_errors_by_distance(model, sim, lambda: np.zeros(2), 12, to=to)
    assert samples["wall"].shape == samples["robot"].shape and len(samples["wall"]) > 0
    # the same people at the same steps: only the distance column differs
    np.testing.assert_allclose(samples["wall"][:, 1:], samples["robot"][:, 1:])
    assert (samples["wall"][:, 0] >= 0).all() and (samples["wall"][:, 0] <= 18.0).all()   # the room is 36 m wide
    assert not np.allclose(samples["wall"][:, 0], samples["robot"][:, 0])
    rows = band_statistics(samples["wall"], (0.75, 1.5, 3.0), label="wall_m")
    assert [row["wall_m"] for row in rows] == ["0-0.75", "0.75-1.5", "1.5-3", "3-inf"]
    with pytest.raises(EstimatorError, match="to must be robot or wall, got 'door'"):
        own_errors_by_distance(model, Simulation(SimConfig(scenario="room", num_humans=1)), lambda: None, 1, to="door")
