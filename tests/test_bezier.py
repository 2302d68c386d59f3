"""Bezier candidates: Bernstein matrix, warm-start shift, speed limit, continuity, fixed rows, seeds."""

import math

import pytest
import torch
from active_planner.bezier import BRAKE_ROW, STRAIGHT_ROW, WARM_START_ROW, BezierSampler, bernstein_matrix
from active_planner.errors import PlannerError

DT = 0.25


def sampler(**kw) -> BezierSampler:
    args = dict(num_samples=64, horizon_steps=10, dt_s=DT, degree=3, max_speed_mps=1.5, spread=0.5)
    args.update(kw)
    return BezierSampler(**args)


def step_speeds(paths: torch.Tensor) -> torch.Tensor:
    return (paths[:, 1:] - paths[:, :-1]).norm(dim=-1) / DT


def test_bernstein_rows_are_a_partition_of_unity_with_the_end_points_exact() -> None:
    tau = torch.linspace(0.0, 1.0, 11, dtype=torch.float64)
    b = bernstein_matrix(4, tau)
    torch.testing.assert_close(b.sum(dim=1), torch.ones(11, dtype=torch.float64))
    assert b[0].tolist() == [1.0, 0.0, 0.0, 0.0, 0.0] and b[-1].tolist() == [0.0, 0.0, 0.0, 0.0, 1.0]
    assert math.isclose(float(b[5, 2]), 6 * 0.5**4)     # C(4,2) 0.5^2 0.5^2


def test_shift_reparametrises_the_same_polynomial_one_step_later() -> None:
    s = sampler()
    points = torch.randn(5, 4, 2, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    shifted = s.evaluate(s.shifted(points))
    tau = (torch.arange(11, dtype=torch.float64) + 1) / 10
    later = bernstein_matrix(3, tau) @ points          # the original at tau + 1/T (beyond 1 at the end)
    torch.testing.assert_close(shifted, later)


@pytest.mark.parametrize("velocity", [(0.0, 0.0), (1.0, 0.5), (4.0, -3.0)])
def test_every_step_of_every_candidate_is_within_the_speed_limit(velocity) -> None:
    s = sampler(spread=2.0)
    out = s.sample(torch.tensor([1.0, 2.0]), torch.tensor(velocity), torch.tensor([30.0, 2.0]), None,
                   torch.Generator().manual_seed(0))
    assert out.paths.shape == (64, 11, 2) and out.control_points.shape == (64, 4, 2)
    assert float(step_speeds(out.paths).max()) <= 1.5 + 1e-9
    torch.testing.assert_close(out.paths[:, 0], torch.tensor([1.0, 2.0], dtype=torch.float64).expand(64, 2))


def test_first_control_points_continue_the_current_velocity() -> None:
    s = sampler(spread=0.05)
    start, velocity = torch.tensor([0.0, 0.0]), torch.tensor([0.6, 0.2])
    out = s.sample(start, velocity, torch.tensor([1.0, 0.0]), None, torch.Generator().manual_seed(2))
    rows = [r for r in range(3, 64)]
    expected = (start + velocity * s.horizon_s / 3).double()
    # slow, short curves are not scaled: P1 - P0 = v * horizon / n exactly
    torch.testing.assert_close(out.control_points[rows, 1], expected.expand(len(rows), 2))


def test_fixed_rows_straight_brake_and_warm_start() -> None:
    s = sampler()
    start, velocity, carrot = torch.tensor([0.0, 0.0]), torch.tensor([1.0, 0.0]), torch.tensor([0.0, 10.0])
    out = s.sample(start, velocity, carrot, None, torch.Generator().manual_seed(3))
    # straight: along the carrot direction, clipped to the reach (3.75 m), constant speed 1.5 m/s
    torch.testing.assert_close(out.paths[STRAIGHT_ROW, -1], torch.tensor([0.0, 3.75], dtype=torch.float64))
    torch.testing.assert_close(step_speeds(out.paths[STRAIGHT_ROW:STRAIGHT_ROW + 1])[0],
                               torch.full((10,), 1.5, dtype=torch.float64))
    # brake: decelerates along the current velocity to P1 = v * horizon / 3
    torch.testing.assert_close(out.paths[BRAKE_ROW, -1], torch.tensor([2.5 / 3, 0.0], dtype=torch.float64))
    assert float(step_speeds(out.paths[BRAKE_ROW:BRAKE_ROW + 1])[0, -1]) < 0.1
    # warm start: the previous (slow) curve shifted one step, re-anchored at the new state
    previous = torch.tensor([[0.0, 0.0], [0.3, 0.0], [0.6, 0.2], [0.9, 0.4]], dtype=torch.float64)
    moved = s.evaluate(previous[None])[0, 1]
    again = s.sample(moved, velocity * 0.3, carrot, previous, torch.Generator().manual_seed(4))
    expected = s.shifted(previous[None])[0]
    torch.testing.assert_close(again.control_points[WARM_START_ROW, 2:], expected[2:])
    torch.testing.assert_close(again.control_points[WARM_START_ROW, 0], moved)
    torch.testing.assert_close(again.control_points[WARM_START_ROW, 1], moved + velocity.double() * 0.3 * s.horizon_s / 3)


def test_same_seed_same_candidates_other_seed_others() -> None:
    s = sampler()
    args = (torch.tensor([0.0, 0.0]), torch.tensor([0.5, 0.0]), torch.tensor([5.0, 0.0]), None)
    a = s.sample(*args, torch.Generator().manual_seed(7)).paths
    b = s.sample(*args, torch.Generator().manual_seed(7)).paths
    c = s.sample(*args, torch.Generator().manual_seed(8)).paths
    assert torch.equal(a, b) and not torch.equal(a, c)


@pytest.mark.parametrize("kw,match", [(dict(num_samples=3), "num_samples"), (dict(degree=1), "bezier_degree"),
                                      (dict(max_speed_mps=0.0), "max_speed_mps")])
def test_bad_settings_are_refused(kw, match) -> None:
    with pytest.raises(PlannerError, match=match):
        sampler(**kw)
