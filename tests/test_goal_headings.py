"""The goal as a nuisance of the personality filter: hypotheses expand the features, b(g | phi)
follows the evidence and drifts between bins, a crowd that detours is estimated better, and
the track's own heading as one more hypothesis serves a crowd that walks straight at its goals."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from crowd_sim_node.motion import make_motion_model
from crowd_sim_node.simulation import SimConfig, Simulation
from personality_estimator import belief
from personality_estimator.errors import ConfigError
from personality_estimator.estimator import EstimatorConfig, Observation, PersonalityEstimator
from personality_estimator.features import Features
from personality_estimator.goal_headings import GoalHeadingBeliefs, GoalHeadingConfig, expand_headings


def features(facing_yaw: list[float]) -> Features:
    count = len(facing_yaw)
    state = np.zeros((count, 14), dtype=np.float32)
    state[:, -2:] = [0.25, 0.75]                       # the track's own estimate, whatever it was
    return Features(state=state, rays=np.ones((count, 3), dtype=np.float32),
                    neighbours=np.zeros((count, 2, 5, 4), dtype=np.float32),
                    neighbour_mask=np.zeros((count, 2), dtype=np.float32),
                    facing_yaw=np.asarray(facing_yaw, dtype=np.float32))


def test_each_hypothesis_sets_a_moving_persons_heading_in_their_ego_frame() -> None:
    config = GoalHeadingConfig(hypotheses=4, track_hypothesis=False)
    expanded = expand_headings(features([math.pi / 2, 0.0]), np.array([True, False]), config)
    assert len(expanded) == 8 and expanded.rays.shape == (8, 3) and expanded.neighbours.shape == (8, 2, 5, 4)
    moving = expanded.state[0::2, -2:]        # rows g * B + 0: facing +y, headings 0, 90, 180, 270 deg
    np.testing.assert_allclose(moving, [[0, -1], [1, 0], [0, 1], [-1, 0]], atol=1e-6)
    standing = expanded.state[1::2, -2:]      # faces its heading: keeps the track's estimate
    np.testing.assert_allclose(standing, [[0.25, 0.75]] * 4)
    np.testing.assert_allclose(expanded.facing_yaw[0::2], math.pi / 2)


def test_the_goal_belief_follows_the_evidence_and_drifts_to_neighbouring_bins() -> None:
    config = GoalHeadingConfig(hypotheses=8, drift_per_step=0.1, switch_per_step=0.0, track_hypothesis=False)
    goals = GoalHeadingBeliefs(num_personalities=2, config=config)
    np.testing.assert_allclose(goals.predictive(np.array([7]))[0].exp().sum(dim=-1), 1.0)
    scores = torch.full((1, 2, 8), -5.0, dtype=torch.float64)
    scores[0, 0, 3] = 0.0                     # personality 0 explains the step with goal bin 3 only
    first = goals.score(np.array([7]), scores)
    # the first step: the mean likelihood over a uniform goal belief
    np.testing.assert_allclose(first[0], torch.logsumexp(scores[0], dim=-1) - math.log(8))
    for _ in range(5):
        goals.score(np.array([7]), scores)
    prior = goals.predictive(np.array([7]))[0].exp()
    assert prior[0].argmax() == 3 and prior[0, 3] > 0.6
    assert prior[0, 2] == pytest.approx(prior[0, 4]) and prior[0, 2] > 5 * prior[0, 0]   # drift: the neighbours
    np.testing.assert_allclose(prior[1], 1 / 8)             # personality 1 saw no difference between goals
    goals.restart(np.array([7]))
    np.testing.assert_allclose(goals.predictive(np.array([7]))[0].exp(), 1 / 8)


def test_the_tracks_heading_is_the_last_hypothesis_and_keeps_its_belief_between_steps() -> None:
    config = GoalHeadingConfig(hypotheses=4, drift_per_step=0.1, switch_per_step=0.02)
    assert config.count == 5
    walker = features([0.3])
    expanded = expand_headings(walker, np.array([True]), config)
    assert len(expanded) == 5
    np.testing.assert_array_equal(expanded.state[4], walker.state[0])    # the track's estimate, untouched
    goals = GoalHeadingBeliefs(num_personalities=1, config=config)
    scores = torch.full((1, 1, 5), -5.0, dtype=torch.float64)
    scores[0, 0, 4] = 0.0                     # the person walks where their track points
    for _ in range(5):
        goals.score(np.array([3]), scores)
    prior = goals.predictive(np.array([3]))[0, 0].exp()
    np.testing.assert_allclose(prior.sum(), 1.0)
    # no drift out of it, only the new-goal switch spread over every hypothesis
    assert prior[4] > 0.95 and prior[:4].max() <= 0.02 / 5 + 1e-3


def test_a_row_with_a_bad_value_scores_nan_and_keeps_the_goal_belief() -> None:
    goals = GoalHeadingBeliefs(num_personalities=2, config=GoalHeadingConfig(hypotheses=4, track_hypothesis=False))
    evidence = torch.tensor([[[0.0, -3.0, -3.0, -3.0], [0.0, 0.0, 0.0, 0.0]]], dtype=torch.float64)
    goals.score(np.array([1]), evidence)
    before = goals.predictive(np.array([1]))[0]
    bad = evidence.clone()
    bad[0, 1, 2] = math.nan
    assert torch.isnan(goals.score(np.array([1]), bad)).all()
    torch.testing.assert_close(goals.predictive(np.array([1]))[0], before)
    goals.keep_only(set())
    np.testing.assert_allclose(goals.predictive(np.array([1]))[0].exp(), 1 / 4)


@pytest.mark.parametrize("fields,match", [
    (dict(goal_hypotheses=2), "goal_hypotheses"),
    (dict(goal_hypotheses=-1), "goal_hypotheses"),
    (dict(goal_hypotheses=8, goal_drift_per_step=0.6), "drift_per_step"),
    (dict(goal_hypotheses=8, goal_switch_per_step=math.nan), "switch_per_step"),
])
def test_bad_goal_parameters_are_refused_by_name(fields: dict[str, float], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        EstimatorConfig(**fields).validate()


def crowd_errors(motion_model: str, seeds: tuple[int, ...], variants: dict[str, dict[str, object]]
                 ) -> tuple[dict[str, float], dict[str, float]]:
    """PE and entropy per estimator variant, pooled over the people of 8-person crowds (one per
    seed, 300 steps, a standing robot) that every variant saw the same observations of."""
    torch.set_num_threads(1)
    errors: dict[str, list[float]] = {name: [] for name in variants}
    entropies: dict[str, list[float]] = {name: [] for name in variants}
    for seed in seeds:
        config = SimConfig(num_humans=8, seed=seed, motion_model=motion_model)
        sim = Simulation(config, make_motion_model(config))
        estimators = {name: PersonalityEstimator(EstimatorConfig(forget_after_s=0.0, **fields))  # type: ignore[arg-type]
                      for name, fields in variants.items()}
        for _ in range(300):
            ids = sim.visible_humans()
            obs = Observation(sim.time_s, ids, sim.positions[ids].copy(), sim.velocities[ids].copy(),
                              sim.robot_position.copy(), sim.velocities[-1].copy())
            for estimator in estimators.values():
                estimator.update(obs)
            sim.step(np.zeros(2), 0.0)
        truth = np.array([h.expression.pen_expressed for h in sim.humans])
        for name, estimator in estimators.items():
            snapshot = estimator.tracks.snapshot()
            rows = [k for k in range(len(snapshot.ids)) if snapshot.num_updates[k] > 20]
            assert len(rows) >= 3
            log_b = torch.as_tensor(snapshot.log_beliefs[rows])
            expected = belief.expected_personality(log_b, estimator.grid).numpy()
            errors[name] += np.mean((expected - truth[np.asarray(snapshot.ids)[rows]]) ** 2, axis=1).tolist()
            entropies[name] += belief.entropy(log_b).tolist()
    return ({name: float(np.mean(v)) for name, v in errors.items()},
            {name: float(np.mean(v)) for name, v in entropies.items()})


def test_integrating_the_goal_out_estimates_a_detouring_crowd_better() -> None:
    """The paper's crowd (learned-model humans, heading noise pi/6) detours around its neighbours, so
    the heading from the last steps of travel is often far from the goal; the same observations
    give a lower personality error and a lower entropy with the goal integrated out."""
    error, entropy = crowd_errors("learned", (1, 2), {"track": dict(goal_hypotheses=0),
                                                      "goals": dict(goal_hypotheses=12)})
    assert error["goals"] < 0.6 * error["track"] and entropy["goals"] < entropy["track"], (error, entropy)


def test_the_tracks_heading_as_a_hypothesis_serves_a_crowd_that_walks_straight_at_its_goals() -> None:
    """ORCA people walk straight at their goals unless someone is in the way: bins alone put
    their heading up to 15 degrees off and a wrong personality explains that better; with the
    track's heading among the hypotheses the same observations give a lower error."""
    error, _ = crowd_errors("orca", (3, 4), {"bins": dict(goal_hypotheses=12, goal_track_hypothesis=False),
                                             "bins and track": dict(goal_hypotheses=12)})
    assert error["bins and track"] < 0.8 * error["bins"], error
