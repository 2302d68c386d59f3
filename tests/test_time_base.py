"""The estimator's time base: tracks at any rate land on the model's steps, so the beliefs do
not depend on the tracker's rate, jitter or dropped messages."""

import math

import numpy as np
import pytest
from crowd_sim_node.simulation import SimConfig, Simulation
from personality_estimator import personality
from personality_estimator.errors import EstimatorError
from personality_estimator.estimator import (EstimatorConfig, Observation, PersonalityEstimator, crowd_proportions,
                                             scored_proportions)
from personality_estimator.estimator import TrackHistories
from personality_estimator.resample import SampledHistories, TickResampler
from personality_estimator.units import DT_S, T_H


def walker(t: float, ids=(3, 8)) -> Observation:
    """People walking at constant velocity: person i at (i, 0) + (1, 0.5 i) t."""
    ids = np.asarray(ids)
    velocities = np.stack([np.ones(len(ids)), 0.5 * ids], axis=1)
    positions = np.stack([ids.astype(float), np.zeros(len(ids))], axis=1) + velocities * t
    return Observation(t, ids, positions, velocities, np.array([t, -5.0]), np.array([1.0, 0.0]))


def test_stamps_on_the_model_steps_pass_through_unchanged():
    resampler = TickResampler(max_gap_s=1.0)
    for k in range(4):
        obs = walker(k * DT_S)
        (tick,) = resampler.add(obs)
        assert tick.stamp_s == obs.stamp_s
        np.testing.assert_array_equal(tick.positions, obs.positions)
        np.testing.assert_array_equal(tick.robot_position, obs.robot_position)


def test_slow_tracks_are_interpolated_onto_every_step():
    resampler = TickResampler(max_gap_s=1.0)
    ticks = [tick for k in range(6) for tick in resampler.add(walker(0.1 + 0.4 * k))]
    assert [t.stamp_s for t in ticks] == [0.25 * k for k in range(1, 9)]   # 0.1 ... 2.1 s covers 0.25 ... 2.0
    for tick in ticks:
        expected = walker(tick.stamp_s)
        np.testing.assert_allclose(tick.positions, expected.positions, atol=1e-12)
        np.testing.assert_allclose(tick.velocities, expected.velocities, atol=1e-12)
        np.testing.assert_allclose(tick.robot_position, expected.robot_position, atol=1e-12)


def test_fast_tracks_complete_one_step_every_few_messages():
    resampler = TickResampler(max_gap_s=1.0)
    completed = [len(resampler.add(walker(k / 16))) for k in range(1, 33)]
    assert sum(completed) == 8 and max(completed) == 1


def test_people_enter_at_the_next_step_and_gaps_longer_than_max_gap_are_not_bridged():
    resampler = TickResampler(max_gap_s=0.6)
    resampler.add(walker(0.0, ids=[1]))
    (tick,) = resampler.add(walker(0.4, ids=[1, 2]))       # 2 first seen at 0.4: not on the 0.25 step
    assert tick.ids.tolist() == [1]
    resampler.add(walker(0.6, ids=[1, 2]))
    ticks = resampler.add(walker(1.3, ids=[1, 2]))         # 0.7 s since the last sample: nobody on 0.75 ... 1.25
    assert [t.stamp_s for t in ticks] == [0.75, 1.0, 1.25] and all(t.ids.size == 0 for t in ticks)
    assert resampler.add(walker(1.5, ids=[1, 2]))[0].ids.tolist() == [1, 2]


def test_a_bad_message_changes_nothing():
    resampler = TickResampler(max_gap_s=1.0)
    resampler.add(walker(0.0))
    bad = walker(0.3)
    with pytest.raises(EstimatorError, match="NaN"):
        resampler.add(Observation(0.3, bad.ids, bad.positions * np.nan, bad.velocities))
    with pytest.raises(EstimatorError, match="not after"):
        resampler.add(walker(0.0))
    (tick,) = resampler.add(walker(0.3))
    np.testing.assert_allclose(tick.positions, walker(0.25).positions, atol=1e-12)


def orca_crowd(seed: int, humans: int, steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(steps+1, N, 2) positions and velocities of an ORCA crowd of the three categories, and (N,) truth."""
    sim = Simulation(SimConfig(scenario="room", num_humans=humans, crowd="aggressive=1,normal=1,shy=1", seed=seed))
    positions, velocities = [sim.positions[:-1].copy()], [sim.velocities[:-1].copy()]
    for _ in range(steps):
        sim.step(np.zeros(2), 0.0)
        positions.append(sim.positions[:-1].copy())
        velocities.append(sim.velocities[:-1].copy())
    truth = np.array([personality.CATEGORY_NAMES.index(h.category) for h in sim.humans])
    return np.array(positions), np.array(velocities), truth


def track_at(rate_hz: float, positions: np.ndarray, velocities: np.ndarray, seed: int,
             jitter: float = 0.2, drop: float = 0.1) -> PersonalityEstimator:
    """The estimator after a camera-only tracker at `rate_hz` (+-jitter period, `drop` of messages lost)."""
    rng = np.random.default_rng(seed)
    times = np.arange(len(positions)) * DT_S
    estimator = PersonalityEstimator(EstimatorConfig(grid="categories"))
    ids = np.arange(positions.shape[1])
    stamp = 0.0
    while stamp < times[-1]:
        if rng.random() >= drop:
            at = [np.stack([np.interp(stamp, times, series[:, i, d]) for i in ids for d in (0, 1)]).reshape(-1, 2)
                  for series in (positions, velocities)]
            estimator.observe(Observation(round(stamp, 9), ids, at[0], at[1]))
        stamp += (1.0 / rate_hz) * (1.0 + rng.uniform(-jitter, jitter))
    return estimator


@pytest.mark.slow
def test_beliefs_do_not_depend_on_the_tracker_rate():
    """Same crowd at 2.5, 4, 10 and 16 Hz with jitter and drops: measured accuracy 0.75 at every
    rate, mean entropy 0.146-0.158 nats, mean log p(true) -0.79 ... -0.84 (seed 5). Before the
    resampling, 2.5 Hz scored nobody and 16 Hz counted each message as a 0.25 s step."""
    steps = 60
    positions, velocities, truth = orca_crowd(seed=5, humans=24, steps=steps)
    figures = {}
    for rate in (2.5, 4.0, 10.0, 16.0):
        estimator = track_at(rate, positions, velocities, seed=1)
        ids = np.arange(len(truth))
        probabilities = estimator.tracks.beliefs(ids).numpy()
        updates = np.array([estimator.tracks.num_updates(i) for i in ids])
        # every step but the first T_H + 1 (no history to predict from, then a padded one)
        assert updates.min() >= 0.9 * (steps - 1 - T_H), f"{rate} Hz: only {updates.min()} steps scored"
        figures[rate] = (np.mean(probabilities.argmax(axis=1) == truth),
                         np.mean(-np.sum(probabilities * np.log(probabilities), axis=1)),
                         np.mean(np.log(probabilities[ids, truth])))
    accuracy, entropy, log_p_true = figures[4.0]
    for rate, (acc, ent, log_p) in figures.items():
        assert abs(acc - accuracy) <= 0.1, f"{rate} Hz: accuracy {acc:.2f} against {accuracy:.2f} at 4 Hz"
        assert abs(ent - entropy) <= 0.05, f"{rate} Hz: entropy {ent:.3f} against {entropy:.3f} at 4 Hz"
        assert abs(log_p - log_p_true) <= 0.15, f"{rate} Hz: log p(true) {log_p:.2f} against {log_p_true:.2f}"
    assert accuracy > 0.6 and entropy < 0.5 * math.log(3)   # and they did learn something


def test_unscored_people_have_no_category_in_the_crowd_shares():
    estimator = PersonalityEstimator(EstimatorConfig(grid="categories"))
    for k in range(T_H + 3):   # 1 and 2 are scored on the last two steps, 5 arrives on the last
        (report,) = estimator.observe(walker(k * DT_S, ids=[1, 2] if k < T_H + 2 else [1, 2, 5]))
    assert report.num_updates.tolist() == [2, 2, 0]
    shares, counted = scored_proportions(report, estimator.grid)
    assert counted == 2
    np.testing.assert_allclose(shares, crowd_proportions(report.probabilities[:2], estimator.grid))
    assert not np.allclose(shares, crowd_proportions(report.probabilities, estimator.grid))


def test_sampled_histories_equal_the_step_histories_on_model_steps():
    rng = np.random.default_rng(4)
    stepped, sampled = TrackHistories(0.375), SampledHistories(0.375)
    for k in range(30):
        ids = np.array([i for i in range(5) if rng.random() > 0.2])      # people drop out and come back
        positions, robot = rng.normal(size=(len(ids), 2)), rng.normal(size=2)
        for histories in (stepped, sampled):
            histories.update(k * DT_S, ids, positions, robot)
        velocities = rng.normal(size=(len(ids), 2))
        expected, _ = stepped.arrays(ids, velocities, np.zeros(2))
        got, _ = sampled.arrays(ids, velocities, np.zeros(2))
        np.testing.assert_allclose(got, expected, atol=1e-12)


def test_sampled_histories_at_20_hz_are_model_steps_apart():
    histories = SampledHistories(0.375)
    for k in range(60):
        t = k / 20
        histories.update(t, np.array([7]), walker(t, ids=[7]).positions, np.array([t, 0.0]))
    hist, _ = histories.arrays(np.array([7]), np.zeros((1, 2)), np.zeros(2))
    times = 59 / 20 - DT_S * np.arange(hist.shape[0] - 1, -1, -1)
    np.testing.assert_allclose(hist[:, 0], np.stack([walker(t, ids=[7]).positions[0] for t in times]), atol=1e-12)
    np.testing.assert_allclose(hist[:, 1, 0], times, atol=1e-12)      # the robot


def test_a_simulator_at_another_step_is_scored_on_the_models_steps():
    """dt_s 0.5 against the model's 0.25 s: every model step between two messages is interpolated and scored."""
    estimator = PersonalityEstimator(EstimatorConfig(grid="categories"))
    reports = [r for k in range(8) for r in estimator.observe(walker(0.5 * k))]
    assert [r.stamp_s for r in reports] == [0.25 * k for k in range(15)]
    assert reports[-1].num_updates.tolist() == [14 - T_H, 14 - T_H]   # all but the first T_H + 1


def test_beyond_max_agents_the_farthest_people_are_dropped_and_counted():
    estimator = PersonalityEstimator(EstimatorConfig(grid="categories", max_agents=2))
    ids = np.array([1, 2, 3, 4])
    positions = np.array([[9.0, 0.0], [1.0, 0.0], [3.0, 0.0], [0.5, 0.0]])
    (report,) = estimator.observe(Observation(0.0, ids, positions, np.zeros((4, 2)), np.zeros(2), np.zeros(2)))
    assert report.ids.tolist() == [2, 4] and estimator.dropped_agents == 2


def test_a_new_track_is_scored_only_once_its_whole_history_is_observed():
    """A history padded with the first position reads as a person who stood still and set off:
    on recorded walkers that biased the first scored step by -1.1 m/s. So a new track (or one
    back after a gap) is predicted but not scored until its T_H + 1 positions are all real."""
    estimator = PersonalityEstimator(EstimatorConfig(grid="categories"))
    scored = [estimator.observe(walker(k * DT_S, ids=[3]))[0].scored[0] for k in range(T_H + 3)]
    assert scored == [False] * (T_H + 1) + [True, True]
    assert 3 in estimator.predictions()                 # predicted all along, for whoever asks
    histories = TrackHistories(max_gap_s=0.375)
    for k in range(T_H):
        histories.update(k * DT_S, np.array([1]), np.zeros((1, 2)), None)
    assert not histories.complete(np.array([1]))[0]
    histories.update(T_H * DT_S, np.array([1]), np.zeros((1, 2)), None)
    assert histories.complete(np.array([1, 9])).tolist() == [True, False]   # 9: never seen
    histories.update(T_H * DT_S + 1.0, np.array([1]), np.zeros((1, 2)), None)   # back after a gap: starts over
    assert not histories.complete(np.array([1]))[0]
