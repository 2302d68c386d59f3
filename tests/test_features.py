"""Model inputs from world arrays: ego rotation, neighbour selection, masks, heading."""

import numpy as np
import pytest
import torch
from personality_estimator.errors import FeatureError
from personality_estimator.features import (
    MIN_FACING_SPEED_MPS,
    STATE_SIZE,
    build_features,
    estimate_heading,
    facing_yaw,
    to_ego,
    to_world,
)
from personality_estimator.units import D_H_M, DT_S, MAX_NEIGHBOURS, NUM_RAYS, T_H


def straight_history(positions: np.ndarray, velocities: np.ndarray) -> np.ndarray:
    """(T_H+1, A, 2): every agent moved at its constant velocity, ending at `positions`."""
    back = np.arange(T_H, -1, -1)[:, None, None] * DT_S
    return positions[None] - back * velocities[None]


def test_ego_rotation_on_a_hand_made_case() -> None:
    # Subject 0 walks north (+y) at 1 m/s; agent 1 stands 2 m to its east (+x), still.
    positions = np.array([[0.0, 0.0], [2.0, 0.0]])
    velocities = np.array([[0.0, 1.0], [0.0, 0.0]])
    headings = np.array([[0.0, 1.0], [1.0, 0.0]])
    hist = straight_history(positions, velocities)
    f = build_features(hist, velocities, headings, np.array([0]), np.full((1, NUM_RAYS), 3.0))

    assert f.facing_yaw[0] == pytest.approx(np.pi / 2)
    assert f.state.shape == (1, STATE_SIZE)
    np.testing.assert_allclose(f.state[0, :2], [1.0, 0.0], atol=1e-6)                 # moving along x
    np.testing.assert_allclose(f.state[0, 2:2 + 2 * T_H], np.tile([1.0, 0.0], T_H), atol=1e-6)  # directions only
    np.testing.assert_allclose(f.state[0, -2:], [1.0, 0.0], atol=1e-6)                # heading ahead
    # East of a north-walking person is its right: ego y = -2; it stands still (own velocity 0).
    assert f.neighbour_mask[0].tolist() == [1.0] + [0.0] * (MAX_NEIGHBOURS - 1)
    np.testing.assert_allclose(f.neighbours[0, 0, -1], [0.0, -2.0, 0.0, 0.0], atol=1e-6)
    # History positions are relative to the subject's current position: a still neighbour stays put.
    np.testing.assert_allclose(f.neighbours[0, 0, 0, :2], [0.0, -2.0], atol=1e-6)
    assert np.all(f.neighbours[0, 1:] == 0.0)
    np.testing.assert_allclose(f.rays, 3.0 / D_H_M)
    assert all(a.dtype == np.float32 for a in (f.state, f.rays, f.neighbours, f.neighbour_mask, f.facing_yaw))


def test_standing_subject_faces_its_heading() -> None:
    positions = np.array([[0.0, 0.0], [1.0, 1.0]])
    velocities = np.array([[0.01, 0.0], [0.0, 0.0]])
    headings = np.array([[-1.0, 0.0], [1.0, 0.0]])
    f = build_features(straight_history(positions, velocities), velocities, headings, np.array([0]),
                       np.full((1, NUM_RAYS), 1.0))
    assert f.facing_yaw[0] == pytest.approx(np.pi)
    np.testing.assert_allclose(f.state[0, -2:], [1.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(f.state[0, :2], [0.0, 0.0], atol=1e-6)   # too slow to show a direction


def test_no_speed_reaches_the_state() -> None:
    """The own speed must come from phi: twice the speed gives the same state."""
    positions = np.array([[0.0, 0.0], [2.0, 1.0]])
    headings = np.array([[1.0, 0.0], [1.0, 0.0]])
    states = []
    for speed in (0.6, 1.2):
        velocities = np.array([[speed, 0.0], [0.0, 0.5]])
        states.append(build_features(straight_history(positions, velocities), velocities, headings, np.array([0]),
                                     np.full((1, NUM_RAYS), 3.0)))
    np.testing.assert_array_equal(states[0].state, states[1].state)
    np.testing.assert_array_equal(states[0].neighbours, states[1].neighbours)


def test_own_speed_keeps_the_lengths_of_the_own_velocity_and_steps() -> None:
    positions, headings = np.array([[0.0, 0.0], [2.0, 1.0]]), np.array([[1.0, 0.0], [1.0, 0.0]])
    velocities = np.array([[1.2, 0.0], [0.0, 0.5]])
    features = build_features(straight_history(positions, velocities), velocities, headings, np.array([0]),
                              np.full((1, NUM_RAYS), 3.0), own_speed=True)
    np.testing.assert_allclose(features.state[0, :2], [1.2, 0.0], atol=1e-6)                 # m/s, ego frame
    np.testing.assert_allclose(features.state[0, 2:2 + 2 * T_H].reshape(T_H, 2), [[1.2 * DT_S, 0.0]] * T_H, atol=1e-6)
    np.testing.assert_allclose(features.state[0, -2:], [1.0, 0.0], atol=1e-6)                # the heading stays a unit vector


def test_neighbours_sorted_capped_and_range_limited() -> None:
    rng = np.random.default_rng(0)
    distances = np.array([1.0, 5.0, 2.0, D_H_M + 0.5, 3.0, 4.0, 0.5, 5.5, 1.5, 2.5, 3.5])
    angles = rng.uniform(-np.pi, np.pi, len(distances))
    others = np.stack([distances * np.cos(angles), distances * np.sin(angles)], axis=1)
    positions = np.vstack([[0.0, 0.0], others])
    velocities = np.zeros_like(positions)
    headings = np.tile([1.0, 0.0], (len(positions), 1))
    f = build_features(straight_history(positions, velocities), velocities, headings, np.array([0]),
                       np.full((1, NUM_RAYS), D_H_M))
    assert f.neighbour_mask[0].sum() == MAX_NEIGHBOURS         # 10 in range, capped at 8
    ranges = np.linalg.norm(f.neighbours[0, :, -1, :2], axis=-1)
    np.testing.assert_allclose(ranges, np.sort(distances[distances <= D_H_M])[:MAX_NEIGHBOURS], atol=1e-5)


def test_observable_mask_excludes_unseen_neighbours() -> None:
    positions = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0], [3.0, 0.0]])
    velocities = np.zeros_like(positions)
    headings = np.tile([1.0, 0.0], (4, 1))
    hist = straight_history(positions, velocities)
    rays = np.full((1, NUM_RAYS), 1.0)
    seen = build_features(hist, velocities, headings, np.array([0]), rays, observable=np.array([True, False, True, True]))
    assert seen.neighbour_mask[0].sum() == 2
    np.testing.assert_allclose(seen.neighbours[0, :2, -1, :2], [[0.0, 2.0], [3.0, 0.0]], atol=1e-6)
    alone = build_features(hist, velocities, headings, np.array([0]), rays, observable=np.array([True, False, False, False]))
    assert alone.neighbour_mask.sum() == 0 and np.all(alone.neighbours == 0.0)


def test_features_do_not_depend_on_agent_order() -> None:
    rng = np.random.default_rng(1)
    num_agents = 30
    positions = rng.uniform(-5, 5, (num_agents, 2))
    velocities = rng.normal(0, 1, (num_agents, 2))
    headings = rng.normal(0, 1, (num_agents, 2))
    headings /= np.linalg.norm(headings, axis=1, keepdims=True)
    hist = straight_history(positions, velocities) + rng.normal(0, 0.01, (T_H + 1, num_agents, 2))
    subjects = np.array([3, 7, 11, 0])
    rays = rng.uniform(0, D_H_M, (len(subjects), NUM_RAYS))
    observable = rng.random(num_agents) < 0.7
    base = build_features(hist, velocities, headings, subjects, rays, observable)

    perm = rng.permutation(num_agents)
    inverse = np.argsort(perm)
    shuffled = build_features(hist[:, perm], velocities[perm], headings[perm], inverse[subjects], rays, observable[perm])
    for name in ("state", "rays", "neighbours", "neighbour_mask", "facing_yaw"):
        np.testing.assert_allclose(getattr(shuffled, name), getattr(base, name), atol=1e-6, err_msg=name)
    # One subject at a time gives the same rows as the batch.
    single = build_features(hist, velocities, headings, subjects[2:3], rays[2:3], observable)
    np.testing.assert_allclose(single.neighbours[0], base.neighbours[2], atol=1e-6)


def test_estimate_heading_follows_travel_and_falls_back_when_standing() -> None:
    track = np.array([[0.0, 0.0], [0.3, 0.1], [0.6, -0.1], [0.9, 0.1], [1.2, -0.1], [1.5, 0.0]])
    np.testing.assert_allclose(estimate_heading(track), [1.0, 0.0], atol=1e-9)
    standing = np.zeros((T_H + 1, 2)) + np.array([2.0, 3.0])
    np.testing.assert_allclose(estimate_heading(standing, fallback=np.array([0.0, -2.0])), [0.0, -1.0])
    np.testing.assert_allclose(estimate_heading(standing), [1.0, 0.0])
    batch = np.stack([track, standing], axis=1)             # (T_H+1, 2 agents, 2)
    out = estimate_heading(batch, fallback=np.array([[1.0, 0.0], [0.0, 1.0]]))
    np.testing.assert_allclose(out, [[1.0, 0.0], [0.0, 1.0]], atol=1e-9)


def test_rotations_round_trip_numpy_and_torch() -> None:
    rng = np.random.default_rng(2)
    v = rng.normal(size=(5, 3, 2))
    yaw = rng.uniform(-np.pi, np.pi, (5, 1))
    np.testing.assert_allclose(to_ego(to_world(v, yaw), yaw), v, atol=1e-12)
    torch_out = to_world(torch.from_numpy(v), torch.from_numpy(yaw))
    np.testing.assert_allclose(torch_out.numpy(), to_world(v, yaw), atol=1e-12)
    np.testing.assert_allclose(to_world(np.array([1.0, 0.0]), np.array(np.pi / 2)), [0.0, 1.0], atol=1e-12)
    assert facing_yaw(np.array([[0.0, MIN_FACING_SPEED_MPS / 2]]), np.array([[-1.0, 0.0]]))[0] == pytest.approx(np.pi)


def test_bad_inputs_raise_feature_error() -> None:
    positions = np.zeros((T_H + 1, 2, 2))
    positions[:, 1] = [1.0, 0.0]
    v = np.zeros((2, 2))
    h = np.tile([1.0, 0.0], (2, 1))
    rays = np.ones((1, NUM_RAYS))
    with pytest.raises(FeatureError, match="positions_hist"):
        build_features(positions[1:], v, h, np.array([0]), rays)
    with pytest.raises(FeatureError, match="subjects"):
        build_features(positions, v, h, np.array([2]), rays)
    with pytest.raises(FeatureError, match="rays"):
        build_features(positions, v, h, np.array([0]), np.ones((1, NUM_RAYS - 1)))
    bad = positions.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(FeatureError, match="non-finite"):
        build_features(bad, v, h, np.array([0]), rays)
