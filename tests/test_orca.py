"""Tests of the RVO2 port: small worlds run with the caller's loop (pref velocity, Euler step)."""

from __future__ import annotations

import numpy as np
import pytest
from crowd_sim_node.orca import (
    AgentArrays,
    Obstacles,
    OrcaError,
    orca_velocities,
    orca_velocities_with_stats,
)

DT_S = 0.25


def _agents(
    count: int,
    radius_m: float | np.ndarray = 0.5,
    max_speed_mps: float = 1.5,
    neighbor_dist_m: float = 10.0,
    max_neighbors: int = 10,
    time_horizon_s: float = 5.0,
    time_horizon_obst_s: float = 5.0,
    active: np.ndarray | None = None,
) -> AgentArrays:
    return AgentArrays(
        radius_m=np.broadcast_to(radius_m, (count,)).astype(float),
        max_speed_mps=np.full(count, max_speed_mps),
        neighbor_dist_m=np.full(count, neighbor_dist_m),
        max_neighbors=np.full(count, max_neighbors),
        time_horizon_s=np.full(count, time_horizon_s),
        time_horizon_obst_s=np.full(count, time_horizon_obst_s),
        active=np.ones(count, dtype=bool) if active is None else active,
    )


def _pref_toward(
    positions: np.ndarray, goals: np.ndarray, speed_mps: float, rng: np.random.Generator
) -> np.ndarray:
    """Goal-directed preferred velocity that stops on the goal, plus RVO2's tiny perturbation."""
    offset = goals - positions
    dist = np.linalg.norm(offset, axis=1, keepdims=True)
    pref = offset / np.maximum(dist, 1e-12) * np.minimum(speed_mps, dist / DT_S)
    angle = rng.uniform(0.0, 2.0 * np.pi, len(positions))
    return pref + rng.uniform(0.0, 1e-4, (len(positions), 1)) * np.c_[np.cos(angle), np.sin(angle)]


def _run(
    positions: np.ndarray,
    goals: np.ndarray,
    agents: AgentArrays,
    obstacles: Obstacles,
    steps: int,
    speed_mps: float = 1.2,
    seed: int = 0,
) -> np.ndarray:
    """Trajectory (steps + 1, A, 2) of agents walking to fixed goals."""
    rng = np.random.default_rng(seed)
    positions = positions.astype(float).copy()
    velocities = np.zeros_like(positions)
    trajectory = [positions.copy()]
    for _ in range(steps):
        pref = _pref_toward(positions, goals, speed_mps, rng)
        velocities = orca_velocities(positions, velocities, pref, agents, obstacles, DT_S)
        positions = positions + velocities * DT_S
        trajectory.append(positions.copy())
    return np.array(trajectory)


def _min_pair_gap(trajectory: np.ndarray, radius_m: np.ndarray) -> float:
    """Smallest centre distance minus combined radius over the whole run."""
    diff = trajectory[:, :, None, :] - trajectory[:, None, :, :]
    gap = np.linalg.norm(diff, axis=-1) - (radius_m[:, None] + radius_m[None, :])
    count = len(radius_m)
    return float(gap[:, ~np.eye(count, dtype=bool)].min())


def _square(half_m: float, clockwise: bool) -> np.ndarray:
    square = np.array([[-half_m, -half_m], [half_m, -half_m], [half_m, half_m], [-half_m, half_m]])
    return square[::-1] if clockwise else square


def test_head_on_swap_reaches_goals_and_passes_on_opposite_sides() -> None:
    start = np.array([[-5.0, 0.0], [5.0, 0.02]])
    goals = start[::-1].copy()
    trajectory = _run(start, goals, _agents(2), Obstacles.empty(), steps=120)
    assert np.linalg.norm(trajectory[-1] - goals, axis=1).max() < 0.05
    assert _min_pair_gap(trajectory, np.full(2, 0.5)) > -1e-6
    closest = np.argmin(np.linalg.norm(trajectory[:, 0] - trajectory[:, 1], axis=1))
    lateral = trajectory[closest, :, 1] - start[:, 1]
    assert lateral[0] * lateral[1] < 0.0  # each steps aside to its own side
    assert min(abs(lateral[0]), abs(lateral[1])) > 0.2


def test_right_angle_crossing_reaches_goals_without_overlap() -> None:
    start = np.array([[-5.0, 0.0], [0.0, -5.0]])
    goals = np.array([[5.0, 0.0], [0.0, 5.0]])
    trajectory = _run(start, goals, _agents(2), Obstacles.empty(), steps=120)
    assert np.linalg.norm(trajectory[-1] - goals, axis=1).max() < 0.05
    assert _min_pair_gap(trajectory, np.full(2, 0.5)) > -1e-6


@pytest.mark.parametrize(
    "polygon",
    [
        np.array([[2.0, -3.0], [2.0, 3.0]]),  # thin wall
        np.array([[2.0, -3.0], [3.0, -3.0], [3.0, 3.0], [2.0, 3.0]]),  # solid block
    ],
    ids=["thin_wall", "block"],
)
def test_agent_driven_into_wall_never_passes_it(polygon: np.ndarray) -> None:
    rng = np.random.default_rng(1)
    agents = _agents(1)
    obstacles = Obstacles.from_polygons([polygon])
    positions, velocities = np.zeros((1, 2)), np.zeros((1, 2))
    for step in range(200):
        # Head-on first, then obliquely into the wall.
        pref = np.array([[1.5, 0.0]]) if step < 100 else np.array([[1.2, rng.uniform(-1.0, 1.0)]])
        velocities = orca_velocities(positions, velocities, pref, agents, obstacles, DT_S)
        positions = positions + velocities * DT_S
        if abs(positions[0, 1]) < 3.0:
            assert positions[0, 0] <= 2.0 - 0.5 + 1e-6
    assert positions[0, 0] > 1.0  # it did press against the wall


def test_agents_in_a_closed_box_stay_inside() -> None:
    rng = np.random.default_rng(2)
    half_m, radius_m = 2.0, 0.3
    agents = _agents(4, radius_m=radius_m, max_speed_mps=2.0)
    obstacles = Obstacles.from_polygons([_square(half_m, clockwise=True)])
    positions = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    velocities = np.zeros_like(positions)
    for _ in range(400):
        pref = rng.normal(0.0, 3.0, positions.shape)  # push hard in random directions
        velocities = orca_velocities(positions, velocities, pref, agents, obstacles, DT_S)
        positions = positions + velocities * DT_S
        assert np.abs(positions).max() <= half_m - radius_m + 1e-6


def test_dense_crowd_overlaps_stay_rare_shallow_and_brief_and_flow_goes_on() -> None:
    """100 agents at about 35 % area density with random goals.

    The 3-D LP trades small overlaps for feasibility here: the C++ RVO2 in this very setup
    dips to 0.51-0.90 of the combined radius (worst pair, by seed) with 1-6e-4 of pair-steps
    below 0.95, so the bounds below are RVO2's behaviour with margin, not a tighter promise.
    """
    rng = np.random.default_rng(3)
    count, half_m, steps, speed_mps = 100, 6.0, 2000, 1.2
    radius = rng.uniform(0.3, 0.5, count)
    agents = _agents(count, radius_m=radius, max_speed_mps=1.5, time_horizon_s=2.0,
                     time_horizon_obst_s=2.0)  # fmt: skip
    obstacles = Obstacles.from_polygons([_square(half_m, clockwise=True)])
    positions = np.empty((count, 2))
    placed = 0
    while placed < count:  # non-overlapping start
        candidate = rng.uniform(-half_m + 0.5, half_m - 0.5, 2)
        gaps = np.linalg.norm(positions[:placed] - candidate, axis=1) - radius[:placed]
        if np.all(gaps > radius[placed] + 0.05):
            positions[placed] = candidate
            placed += 1
    goals = rng.uniform(-half_m + 0.5, half_m - 0.5, (count, 2))
    velocities = np.zeros_like(positions)
    combined = radius[:, None] + radius[None, :]
    pairs = np.triu_indices(count, 1)
    arrivals = np.zeros(steps, dtype=int)
    num_lp3 = 0
    worst_ratio = np.inf
    below = np.zeros(len(pairs[0]), dtype=int)  # consecutive steps each pair is below 0.95
    longest_below = 0
    pair_steps_below = 0
    for step in range(steps):
        pref = _pref_toward(positions, goals, speed_mps, rng)
        velocities, used = orca_velocities_with_stats(
            positions, velocities, pref, agents, obstacles, DT_S
        )
        num_lp3 += used
        positions = positions + velocities * DT_S
        dist = np.linalg.norm(positions[:, None] - positions[None, :], axis=-1)
        ratio = (dist / combined)[pairs]
        worst_ratio = min(worst_ratio, float(ratio.min()))
        below = (below + 1) * (ratio < 0.95)
        longest_below = max(longest_below, int(below.max()))
        pair_steps_below += int((ratio < 0.95).sum())
        assert np.all(np.abs(positions) <= half_m - radius[:, None] + 1e-6)
        arrived = np.linalg.norm(positions - goals, axis=1) < 0.2
        arrivals[step] = arrived.sum()
        goals[arrived] = rng.uniform(-half_m + 0.5, half_m - 0.5, (arrived.sum(), 2))
    assert num_lp3 > 0  # the crowd is dense enough to need the 3-D fallback
    assert worst_ratio > 0.5
    assert pair_steps_below / (steps * len(pairs[0])) < 1e-3
    assert longest_below < 60  # every overlap is resolved within 15 s
    late = arrivals[steps // 2 :]
    assert late.sum() > 30  # still arriving late in the run: no permanent deadlock
    assert np.all(late.reshape(4, -1).sum(axis=1) > 0)


def test_inactive_agent_keeps_its_velocity_and_is_avoided() -> None:
    active = np.array([True, False])
    agents = _agents(2, active=active)
    rng = np.random.default_rng(4)
    positions = np.array([[-5.0, 0.02], [0.0, 0.0]])
    goal = np.array([5.0, 0.02])
    robot_velocity = np.array([0.1, 0.0])
    velocities = np.array([[0.0, 0.0], robot_velocity])
    min_gap = np.inf
    for _ in range(120):
        pref = _pref_toward(positions, np.array([goal, [-3.0, 0.0]]), 1.2, rng)
        velocities = orca_velocities(positions, velocities, pref, agents, Obstacles.empty(), DT_S)
        np.testing.assert_array_equal(velocities[1], robot_velocity)
        positions = positions + velocities * DT_S
        min_gap = min(min_gap, np.linalg.norm(positions[0] - positions[1]) - 1.0)
    assert np.linalg.norm(positions[0] - goal) < 0.05
    assert min_gap > -0.05  # it assumes reciprocity, so it may shave the robot slightly


def test_collision_case_pushes_overlapping_agents_apart() -> None:
    positions = np.array([[0.0, 0.0], [0.5, 0.0]])  # overlapping by 0.5 m
    velocities = orca_velocities(
        positions, np.zeros((2, 2)), np.zeros((2, 2)), _agents(2), Obstacles.empty(), DT_S
    )
    assert velocities[0, 0] < 0.0 < velocities[1, 0]
    # Half the separation each within one step: 0.5 m / 2 / dt.
    np.testing.assert_allclose(np.abs(velocities[:, 0]), 1.0, atol=1e-9)


def test_from_polygons_splits_like_rvo2_and_keeps_links() -> None:
    room = _square(8.0, clockwise=True)
    block = np.array([[1.0, 1.0], [3.0, 1.0], [3.0, 2.0], [1.0, 2.0]])
    obstacles = Obstacles.from_polygons([room, block, np.array([[-4.0, -3.0], [-1.0, -3.5]])])
    count = len(obstacles.point)
    assert count > 10  # the block's and the wall's lines cut the room's walls
    index = np.arange(count)
    np.testing.assert_array_equal(obstacles.next_index[obstacles.prev_index], index)
    np.testing.assert_array_equal(np.sort(obstacles.tree_vertex), index)  # each edge once
    assert not obstacles.is_convex[:4].any() and obstacles.is_convex[4:].all()
    edge = obstacles.point[obstacles.next_index] - obstacles.point
    np.testing.assert_allclose(edge / np.linalg.norm(edge, axis=1)[:, None], obstacles.unit_dir)


def test_bad_input_raises_orca_error_naming_the_problem() -> None:
    agents = _agents(2)
    good = np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((2, 2))
    with pytest.raises(OrcaError, match="positions must be finite"):
        orca_velocities(np.array([[0.0, np.nan], [1.0, 0.0]]), *good[1:], agents,
                        Obstacles.empty(), DT_S)  # fmt: skip
    with pytest.raises(OrcaError, match="velocities must have shape"):
        orca_velocities(good[0], np.zeros((3, 2)), good[2], agents, Obstacles.empty(), DT_S)
    with pytest.raises(OrcaError, match="dt_s"):
        orca_velocities(*good, agents, Obstacles.empty(), 0.0)
    with pytest.raises(OrcaError, match="radius_m must be > 0"):
        _agents(2, radius_m=np.array([0.3, -0.1]))
    with pytest.raises(OrcaError, match="time_horizon_s must be > 0"):
        _agents(2, time_horizon_s=0.0)
    with pytest.raises(OrcaError, match="max_neighbors must be >= 0"):
        _agents(2, max_neighbors=-1)
    with pytest.raises(OrcaError, match="active must be a bool array"):
        _agents(2, active=np.ones(2))
    with pytest.raises(OrcaError, match="polygon 0 must have shape"):
        Obstacles.from_polygons([np.array([[0.0, 0.0]])])
    with pytest.raises(OrcaError, match="polygon 1 has coincident"):
        Obstacles.from_polygons([_square(1.0, False), np.array([[0.0, 0.0], [0.0, 0.0]])])
    assert issubclass(OrcaError, ValueError)


_WORLD = [
    _square(8.0, clockwise=True),
    np.array([[1.0, 1.0], [3.0, 1.0], [3.0, 2.0], [1.0, 2.0]]),
    np.array([[-4.0, -3.0], [-1.0, -3.5]]),
    np.array([[-3.0, 2.0], [-1.0, 2.0], [-1.0, 4.0], [-2.0, 3.0], [-3.0, 4.0]]),  # non-convex
]

# RVO2 2.0.3 (C++, float32) on _recorded_snapshot() in _WORLD: 4 agents need the 3-D LP,
# 17 see obstacle lines (some obstacles already covered), 1-11 lines per agent.
_RVO2_VELOCITIES = np.array([
    [0.73986, 0.67276], [0.99429, 0.05405], [0.22096, -1.13305], [-0.65630, -1.08195],
    [-1.22489, 0.15151], [-0.77023, 0.77150], [0.20021, -0.33127], [0.24247, -0.35329],
    [0.96261, 0.61774], [0.25473, -0.16335], [-0.30733, 0.67836], [-0.97817, 0.61265],
    [-0.46330, -0.35002], [-0.14249, -0.28479], [-1.31988, 0.78569], [0.10191, 0.51628],
    [0.67699, -1.76303], [-0.32689, -0.05693], [-0.32508, -0.10740], [-0.17773, 0.37137],
    [0.14315, 0.45557], [1.95179, -0.32530], [0.95297, -0.47670], [0.48409, 0.18515],
])  # fmt: skip


def _recorded_snapshot() -> tuple[np.ndarray, np.ndarray, np.ndarray, AgentArrays]:
    """24 agents around _WORLD's obstacles, from closed-form sequences (no RNG stream)."""
    i = np.arange(24.0)
    frac = (i * 0.6180339887) % 1.0
    centres = np.array([[2.0, 0.2], [-2.5, -2.2], [-2.0, 1.2], [7.0, 7.0]])
    positions = centres[i.astype(int) % 4] + 1.1 * np.c_[np.sin(1.7 * i), np.cos(2.3 * i)]
    velocities = np.c_[np.sin(0.9 * i + 1.0), np.cos(1.3 * i)]
    pref = 1.3 * np.c_[np.cos(0.7 * i), np.sin(1.1 * i + 2.0)]
    agents = AgentArrays(
        radius_m=0.2 + 0.3 * frac,
        max_speed_mps=1.0 + frac,
        neighbor_dist_m=3.0 + 7.0 * frac[::-1],
        max_neighbors=1 + i.astype(int) % 7,
        time_horizon_s=1.0 + 9.0 * frac[::-1],
        time_horizon_obst_s=0.5 + 4.5 * frac,
        active=np.ones(24, dtype=bool),
    )
    return positions, velocities, pref, agents


def test_matches_recorded_rvo2_velocities() -> None:
    velocities, num_lp3 = orca_velocities_with_stats(
        *_recorded_snapshot(), Obstacles.from_polygons(_WORLD), DT_S
    )
    assert num_lp3 == 4
    np.testing.assert_allclose(velocities, _RVO2_VELOCITIES, atol=2e-5)


def _rvo2_step(module, positions, velocities, pref, agents, polygons):  # type: ignore[no-untyped-def]
    simulator = module.RVOSimulator()
    simulator.set_time_step(DT_S)
    for i in range(len(positions)):
        simulator.add_agent(
            tuple(positions[i]), float(agents.neighbor_dist_m[i]), int(agents.max_neighbors[i]),
            float(agents.time_horizon_s[i]), float(agents.time_horizon_obst_s[i]),
            float(agents.radius_m[i]), float(agents.max_speed_mps[i]), tuple(velocities[i]),
        )  # fmt: skip
        simulator.set_agent_pref_velocity(i, tuple(pref[i]))
    for polygon in polygons:
        simulator.add_obstacle([tuple(vertex) for vertex in polygon])
    simulator.process_obstacles()
    simulator.do_step()
    new = np.array([simulator.get_agent_velocity(i).to_tuple() for i in range(len(positions))])
    lines = [
        [simulator.get_agent_orca_line(i, k) for k in range(simulator.get_agent_num_orca_lines(i))]
        for i in range(len(positions))
    ]
    return new, lines


def _worst_violation(velocity: np.ndarray, lines: list) -> float:  # type: ignore[type-arg]
    """Largest distance of velocity on the wrong side of RVO2's ORCA lines (direction, point)."""
    return max(
        d[0] * (p[1] - velocity[1]) - d[1] * (p[0] - velocity[0]) for d, p in lines
    )


def test_matches_rvo2_reference_on_random_snapshots() -> None:
    """Against the C++ RVO2 (float32) through the pyrvo bindings (a test dependency: never skipped)."""
    import pyrvo as module
    rng = np.random.default_rng(5)
    polygons = _WORLD
    obstacles = Obstacles.from_polygons(polygons)
    diffs = []
    for _ in range(60):
        count = 40
        # float32-exact inputs, so both sides start from the same numbers.
        positions = rng.uniform(-7.5, 7.5, (count, 2)).astype(np.float32).astype(float)
        velocities = rng.normal(0.0, 1.0, (count, 2)).astype(np.float32).astype(float)
        pref = rng.normal(0.0, 1.0, (count, 2)).astype(np.float32).astype(float)
        agents = AgentArrays(
            radius_m=rng.uniform(0.2, 0.6, count),
            max_speed_mps=rng.uniform(1.0, 2.0, count),
            neighbor_dist_m=rng.uniform(3.0, 15.0, count),
            max_neighbors=rng.integers(0, 12, count),
            time_horizon_s=rng.uniform(1.0, 10.0, count),
            time_horizon_obst_s=rng.uniform(0.5, 5.0, count),
            active=np.ones(count, dtype=bool),
        )
        reference, lines = _rvo2_step(module, positions, velocities, pref, agents, polygons)
        ours = orca_velocities(positions, velocities, pref, agents, obstacles, DT_S)
        diff = np.abs(ours - reference).max(axis=1)
        diffs.append(diff)
        for i in np.flatnonzero(diff > 1e-3):
            # Larger gaps only where the 3-D LP has ties (or float32 leaves RVO2 outside the
            # speed disc): both must be equally good minimax points of RVO2's own lines.
            assert _worst_violation(ours[i], lines[i]) == pytest.approx(
                _worst_violation(reference[i], lines[i]), abs=1e-4
            )
    diffs = np.concatenate(diffs)
    assert np.median(diffs) < 1e-5
    assert np.mean(diffs > 1e-3) < 0.01
