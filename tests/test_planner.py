"""The planner core: batched inputs and rollout against plain references, the stranger case,
guards (no NaN, speed limit, empty crowd, deadline), determinism, the carrot, and safety."""

import math
import os
import time
from dataclasses import replace

import numpy as np
import pytest
import torch
from active_planner.comfort import ComfortConfig
from active_planner.costs import CostInputs
from active_planner.crowd_features import FeatureBuilder, WallSet
from active_planner.errors import PlannerError
from active_planner.model_ops import JACOBIAN_STEP, ModelOps
from active_planner.coverage import CoverageConfig
from active_planner.planner import (ActivePlanner, evasive_command, no_closing_within, straight_clearance,
                                    turned_courses)
from active_planner.goals import LoopCarrot
from active_planner.planner_io import CostConfig, PlannerConfig, PlannerObservation, body_command
from active_planner.rollout import ConstantVelocityCrowd, CrowdWorld, RolloutConfig, make_learned_crowd
from personality_estimator import personality
from personality_estimator.belief import entropy, expected_personality, uniform, update
from personality_estimator.errors import ModelLoadError
from personality_estimator.estimator import SHIPPED_MODEL, observed_features
from personality_estimator.features import to_world
from personality_estimator.likelihood import (cosine_log_likelihood, gaussian_log_likelihood, robust_log_likelihood,
                                              speed_heading_log_likelihood)
from personality_estimator.model import BehaviourModel, ModelConfig, load_model
from personality_estimator.scenarios import make_scenario
from personality_estimator.units import DT_S, T_H

GAUSSIAN = dict(likelihood="gaussian", sigma_mps=0.2)
EXACT = RolloutConfig(reach_radius_m=math.inf, code_reuse_tolerance_mps=0.0, belief_stride=1, **GAUSSIAN)
TINY = ModelConfig(state_hidden=8, ray_channels=2, ray_code_size=8, neighbour_hidden=8, latent_size=8, head_hidden=8,
                   filter_hidden=8)


def seeded_model(config: ModelConfig = ModelConfig(), seed: int = 0) -> BehaviourModel:
    torch.manual_seed(seed)
    return BehaviourModel(config).eval()


def shipped_model():
    try:
        return load_model(SHIPPED_MODEL)
    except ModelLoadError:
        return None


def grid27() -> torch.Tensor:
    return torch.as_tensor(personality.representative_grid(27, 0))


def straight_world(positions, velocities, robot, robot_velocity, log_beliefs) -> CrowdWorld:
    """Everyone walked straight at their current velocity over the last T_H steps."""
    positions = np.vstack([np.asarray(positions, float).reshape(-1, 2), robot])
    velocities = np.vstack([np.asarray(velocities, float).reshape(-1, 2), robot_velocity])
    back = (np.arange(T_H + 1) - T_H)[:, None, None] * DT_S
    hist = positions[None] + back * velocities[None]
    return CrowdWorld(torch.as_tensor(hist, dtype=torch.float32), torch.as_tensor(velocities, dtype=torch.float32),
                      torch.as_tensor(log_beliefs, dtype=torch.float64))


def line_paths(start, ends, steps: int = 10) -> torch.Tensor:
    fraction = torch.linspace(0.0, 1.0, steps + 1, dtype=torch.float64)[None, :, None]
    start = torch.as_tensor(start, dtype=torch.float64)
    return start + fraction * (torch.as_tensor(ends, dtype=torch.float64)[:, None] - start)


# ---- model inputs and model pieces -----------------------------------------------------------
@pytest.mark.parametrize("scenario", ["room", "ring"])
def test_batched_inputs_match_the_estimators(scenario) -> None:
    rng = np.random.default_rng(3)
    scene = make_scenario(scenario)
    n = 40
    centre = scene.waypoints[0]
    positions = centre + rng.normal(0.0, 2.5, (n + 1, 2))      # dense: contacts, overlaps and walls in range
    positions[:5] = scene.waypoints[1] + rng.normal(0.0, 0.4, (5, 2))
    velocities = rng.normal(0.0, 1.0, (n + 1, 2))
    velocities[:3] = 0.01                                      # nearly standing: the heading decides the facing
    hist = positions[None] + ((np.arange(T_H + 1) - T_H)[:, None, None] * DT_S) * velocities[None]
    hist[:2, 7] = hist[2, 7]                                    # a short track (padded)
    reference = observed_features(hist, velocities, n, scene.walls)
    builder = FeatureBuilder(WallSet.from_polygons(scene.polygons))
    out = builder.build(torch.as_tensor(hist, dtype=torch.float32)[None], 0, torch.as_tensor(velocities[:n], dtype=torch.float32),
                        torch.zeros(n, dtype=torch.long), torch.arange(n))
    for name in ("state", "rays", "neighbours", "neighbour_mask"):
        np.testing.assert_allclose(getattr(out, name).numpy(), getattr(reference, name), atol=2e-5, err_msg=name)
    facing = out.facing.numpy()
    np.testing.assert_allclose(np.arctan2(facing[:, 1], facing[:, 0]), reference.facing_yaw, atol=1e-5)
    assert len(builder.walls) < len(scene.walls.segments)      # buried edges dropped


def test_the_planner_refuses_a_model_with_own_speed_inputs() -> None:
    with pytest.raises(PlannerError, match="serves the estimator, not the planner"):
        ModelOps(seeded_model(ModelConfig(own_speed=True)), grid27())


def test_model_ops_reproduce_the_model() -> None:
    model = seeded_model()
    ops = ModelOps(model, grid27())
    assert ops.split_encoder
    # the Jacobian in phi: forward differences of the model's own final velocity
    generator = torch.Generator().manual_seed(5)
    state, rays, neighbours, mask = ops._random_inputs(generator)
    encoding = model.encode(state, rays, neighbours, mask)
    phi = torch.randn(len(state), 3, generator=generator) * 0.3
    phi_term = model.head_phi(phi * model.config.phi_scale)
    jacobian = ops.jacobian(ops.heads(encoding, phi_term), phi_term)
    final = lambda p: model.final(encoding.ray_code, model.intermediate(encoding.latent, p))  # noqa: E731
    reference = torch.stack([(final(phi + JACOBIAN_STEP * e) - final(phi)) / JACOBIAN_STEP for e in torch.eye(3)], dim=-1)
    torch.testing.assert_close(jacobian, reference, atol=2e-3, rtol=0.0)


# ---- the rollout -----------------------------------------------------------------------------
def naive_rollout(model, grid, world, robot_paths, score, walls, bound: float = 0.25, sensing_range_m: float = 12.0):
    """Every candidate on its own, every human with the estimator's own inputs, one update per step;
    the expected information from each hypothesis' prediction scored, step by step, under every other
    while the person is within the sensing range of the robot."""
    n, m = world.num_humans, len(grid)
    phi_hat = expected_personality(world.log_beliefs, grid).float()
    paths, beliefs, informations = [], [], []
    for robot in robot_paths.numpy():
        hist, velocities = world.hist.double().numpy().copy(), world.velocities.double().numpy().copy()
        log_b, path = world.log_beliefs.clone(), [hist[-1, :n].copy()]
        divergence = torch.zeros(n, m, m, dtype=torch.float64)
        for t in range(len(robot) - 1):
            features = observed_features(hist, velocities, n, walls)
            with torch.inference_mode():
                _, mu = model(features, phi_hat)
                _, mu_all = model.predict_all(features, grid.float())
            step_divergence = torch.stack([-score(mu_all[:, i], mu_all).double() for i in range(m)], dim=1)
            log_b = update(log_b, score(mu, mu_all))
            mu = mu * torch.clamp(2.75 / mu.norm(dim=-1, keepdim=True), max=1.0)
            v = to_world(mu.double().numpy(), features.facing_yaw.astype(float))
            now = hist[-1].copy()
            now[:n] += v * DT_S
            now[n] = robot[t + 1]
            seen = np.linalg.norm(now[:n] - robot[t + 1], axis=1) <= sensing_range_m
            divergence += torch.as_tensor(seen, dtype=torch.float64)[:, None, None] * step_divergence
            velocities = np.vstack([v, (robot[t + 1] - robot[t]) / DT_S])
            hist = np.concatenate([hist[1:], now[None]])
            path.append(now[:n])
        paths.append(np.stack(path))
        beliefs.append(log_b)
        mixture = torch.logsumexp(world.log_beliefs[:, None, :] - bound * divergence, dim=-1)   # (N, M)
        informations.append(-(world.log_beliefs.exp() * mixture).sum(dim=-1))
    return torch.as_tensor(np.stack(paths)), torch.stack(beliefs), torch.stack(informations)


def small_world(log_beliefs=None):
    positions = [[2.0, 0.5], [-1.0, 2.0], [0.5, -3.0], [14.0, 14.0]]    # the last one far from everything
    velocities = [[-1.0, 0.0], [0.3, -1.1], [0.0, 1.3], [0.5, 0.5]]
    log_beliefs = uniform(4, 27) if log_beliefs is None else log_beliefs
    return straight_world(positions, velocities, [0.0, 0.0], [0.8, 0.0], log_beliefs)


def candidate_paths() -> torch.Tensor:
    return line_paths([0.0, 0.0], [[3.5, 0.0], [2.0, 2.5], [0.0, -3.0], [-1.0, 0.0]])


LIKELIHOOD_CASES = {
    "gaussian": (dict(likelihood="gaussian", sigma_mps=0.2), lambda o, p: gaussian_log_likelihood(o, p, 0.2)),
    "cosine": (dict(likelihood="cosine", alpha=20.0), lambda o, p: cosine_log_likelihood(o, p, 20.0)),
    "speed_heading": (dict(likelihood="speed_heading", sigma_mps=0.2, alpha=20.0),
                      lambda o, p: speed_heading_log_likelihood(o, p, 0.2, 20.0)),
    "robust": (dict(likelihood="robust", sigma_mps=0.2, alpha=20.0),        # weight 1 without a calibration
               lambda o, p: robust_log_likelihood(o, p, 0.2, 20.0, 1.0)),
}


@pytest.mark.parametrize("likelihood", sorted(LIKELIHOOD_CASES))
def test_exact_rollout_matches_a_naive_reference(likelihood) -> None:
    settings, score = LIKELIHOOD_CASES[likelihood]
    model, grid = seeded_model(TINY), grid27()
    scene = make_scenario("room")
    crowd = make_learned_crowd(model, {}, grid, scene, replace(EXACT, **settings))
    log_beliefs = torch.log(torch.distributions.Dirichlet(torch.ones(27, dtype=torch.float64)).sample((4,)))
    world, paths = small_world(log_beliefs), candidate_paths()
    prediction = crowd.predict(world, paths)
    ref_paths, ref_beliefs, ref_information = naive_rollout(model, grid, world, paths, score, scene.walls)
    torch.testing.assert_close(prediction.paths.double(), ref_paths, atol=2e-4, rtol=0.0)
    torch.testing.assert_close(entropy(prediction.tentative_log_beliefs), entropy(ref_beliefs), atol=1e-4, rtol=0.0)
    torch.testing.assert_close(prediction.expected_information, ref_information, atol=1e-4, rtol=1e-4)
    assert bool(prediction.affected.all())


@pytest.mark.parametrize("belief_scoring", ["exact", "linear"])
def test_the_distance_bands_credit_close_probing_with_less_information(belief_scoring) -> None:
    """Bands that widen the likelihood within 3 m of the robot: a person the candidate comes that close to
    is worth less to it, and one who stays beyond every edge is worth what they were without bands."""
    model, grid = seeded_model(TINY), grid27()
    scene = make_scenario("room")
    bands = {"edges_m": [3.0], "speed_scale_ratio": [4.0, 1.0], "alpha_ratio": [4.0, 1.0]}
    config = replace(EXACT, likelihood="speed_heading", sigma_mps=0.2, alpha=20.0, belief_scoring=belief_scoring)
    world, paths = small_world(), candidate_paths()
    plain = make_learned_crowd(model, {}, grid, scene, config).predict(world, paths)
    banded = make_learned_crowd(model, {"calibration": {"robot_distance_bands": bands}}, grid, scene, config).predict(
        world, paths)
    near = (paths[:, :, None] - plain.paths[:, :, :].double()).norm(dim=-1).amin(dim=1) < 3.0     # (K, N)
    assert bool(near.any())
    assert bool((banded.expected_information[near] < plain.expected_information[near] - 1e-6).all())
    torch.testing.assert_close(banded.expected_information[:, 3], plain.expected_information[:, 3])
    assert bool((banded.expected_information <= plain.expected_information + 1e-9).all())


def test_the_gate_is_exact_for_humans_out_of_reach() -> None:
    model, grid = seeded_model(TINY), grid27()
    scene = make_scenario("room")
    world, paths = small_world(), candidate_paths()
    exact = make_learned_crowd(model, {}, grid, scene, EXACT).predict(world, paths)
    gated = make_learned_crowd(model, {}, grid, scene, RolloutConfig(code_reuse_tolerance_mps=0.0, **GAUSSIAN)).predict(
        world, paths)
    assert not bool(gated.affected[:, 3].any())                 # 20 m away: predicted once, robot-free
    torch.testing.assert_close(gated.paths, exact.paths, atol=1e-4, rtol=0.0)
    torch.testing.assert_close(entropy(gated.tentative_log_beliefs), entropy(exact.tentative_log_beliefs), atol=1e-6,
                               rtol=0.0)


def test_default_approximations_stay_within_the_reported_tolerance() -> None:
    """Defaults against the exact rollout on a crowded snapshot (tolerances from the benchmark's study)."""
    from scipy.stats import spearmanr

    rng = np.random.default_rng(11)
    n = 12
    positions = rng.uniform(-5.0, 5.0, (n, 2))
    velocities = rng.normal(0.0, 0.9, (n, 2))
    world = straight_world(positions, velocities, [0.0, 0.0], [0.5, 0.3], uniform(n, 27))
    scene = make_scenario("room")
    model, grid = seeded_model(), grid27()
    sampler_planner = ActivePlanner(PlannerConfig(), CostConfig(), ComfortConfig(), scene, ConstantVelocityCrowd())
    paths = sampler_planner.sampler.sample(torch.zeros(2), torch.tensor([0.5, 0.3]), torch.tensor([2.5, 0.0]), None,
                                           torch.Generator().manual_seed(0)).paths
    results = {}
    for name, config in (("exact", EXACT), ("default", RolloutConfig(**GAUSSIAN))):
        planner = ActivePlanner(PlannerConfig(), CostConfig(), ComfortConfig(), scene,
                                make_learned_crowd(model, {}, grid, scene, config))
        results[name] = planner.score(world, paths, np.array([2.5, 0.0]), 1.0)
    (exact, exact_prediction), (approx, approx_prediction) = results["exact"], results["default"]
    total = lambda costs: sum(costs.values()).numpy()  # noqa: E731
    assert spearmanr(total(exact), total(approx)).statistic > 0.97
    entropy_error = (entropy(approx_prediction.tentative_log_beliefs) - entropy(exact_prediction.tentative_log_beliefs)).abs()
    assert float(entropy_error.mean()) < 0.02
    assert float((approx_prediction.paths - exact_prediction.paths).norm(dim=-1).max()) < 0.5


def test_finalists_get_the_same_costs_as_in_the_full_rollout_and_the_rest_cannot_win() -> None:
    rng = np.random.default_rng(12)
    n = 10
    log_beliefs = torch.log(torch.distributions.Dirichlet(torch.ones(27, dtype=torch.float64)).sample((n,)))
    world = straight_world(rng.uniform(-5.0, 5.0, (n, 2)), rng.normal(0.0, 0.9, (n, 2)), [0.0, 0.0], [0.5, 0.3],
                           log_beliefs)
    scene = make_scenario("room")
    crowd = make_learned_crowd(seeded_model(), {}, grid27(), scene, RolloutConfig(**GAUSSIAN))
    planners = {kf: ActivePlanner(PlannerConfig(finalists=kf), CostConfig(), ComfortConfig(), scene, crowd) for kf in (0, 12)}
    paths = planners[0].sampler.sample(torch.zeros(2), torch.tensor([0.5, 0.3]), torch.tensor([2.5, 0.0]), None,
                                       torch.Generator().manual_seed(0)).paths
    full, _ = planners[0].score(world, paths, np.array([2.5, 0.0]), 1.0)
    screened, prediction = planners[12].score(world, paths, np.array([2.5, 0.0]), 1.0)
    rolled = torch.isfinite(screened["active"])
    assert int(rolled.sum()) == 12 == len(prediction.paths) and bool(rolled[:3].all())     # the fixed three always
    for name in full:
        torch.testing.assert_close(screened[name][rolled], full[name][rolled], atol=1e-6, rtol=0.0)
        assert bool(torch.isinf(screened[name][~rolled]).all())
    # without information to gain the model-free cost (everyone walking on) decides alone; it bounds the full cost
    inactive, _ = planners[12].score(world, paths, np.array([2.5, 0.0]), 0.0)
    offsets = torch.arange(paths.shape[1], dtype=torch.float64)[:, None, None] * DT_S
    walking_on = world.hist[-1, :n].double() + offsets * world.velocities[:n].double()
    collision = CostConfig().terms(scene)[1]
    walking_inputs = CostInputs(paths, walking_on.expand(len(paths), -1, -1, -1), world.log_beliefs,
                                world.log_beliefs.expand(len(paths), -1, -1), torch.tensor([2.5, 0.0]), walking_on)
    model_free = full["goal"] + full["walls"] + collision(walking_inputs)
    assert bool((full["collision"] >= collision(walking_inputs) - 1e-9).all())
    ranked = [int(r) for r in torch.argsort(model_free) if r > 2]
    assert set(torch.isfinite(inactive["goal"]).nonzero().flatten().tolist()) == {0, 1, 2} | set(ranked[:9])
    with pytest.raises(PlannerError, match="finalists"):
        PlannerConfig(finalists=2).validate()
    with pytest.raises(PlannerError, match="finalists_by_bound"):
        PlannerConfig(finalists_by_bound=1.5).validate()


class BlockingCrowd(ConstantVelocityCrowd):
    """Walks everyone on, except that the model foresees person 0 stepping into the robot's way at `spot`."""

    def __init__(self, spot) -> None:
        self.spot = torch.as_tensor(spot, dtype=torch.float32)

    def predict(self, world, robot_paths, deadline=None):
        prediction = super().predict(world, robot_paths, deadline)
        paths = prediction.paths.clone()
        paths[:, 1:, 0] = self.spot
        return replace(prediction, paths=paths)


def test_finalists_roll_out_more_when_the_model_foresees_trouble_the_screen_does_not() -> None:
    # person 0 walks on far away (the screen sees no one), but the model puts them 1.5 m ahead on the way
    world = straight_world([[-9.0, -9.0]], [[0.0, -1.0]], [0.0, 0.0], [1.0, 0.0], uniform(1, 27))
    scene = make_scenario("room")
    planners = {kf: ActivePlanner(PlannerConfig(finalists=kf), CostConfig(), ComfortConfig(), scene,
                                  BlockingCrowd([1.5, 0.0])) for kf in (0, 12)}
    paths = planners[0].sampler.sample(torch.zeros(2), torch.tensor([1.0, 0.0]), torch.tensor([2.5, 0.0]), None,
                                       torch.Generator().manual_seed(0)).paths
    timings: dict[str, float] = {}
    full, _ = planners[0].score(world, paths, np.array([2.5, 0.0]), 1.0)
    screened, prediction = planners[12].score(world, paths, np.array([2.5, 0.0]), 1.0, timings=timings)
    rolled = torch.isfinite(screened["goal"])
    assert timings["batches"] > 1 and int(rolled.sum()) > 12 and len(prediction.paths) == int(rolled.sum())
    total = lambda costs: sum(costs.values())  # noqa: E731
    assert int(torch.argmin(total(screened))) == int(torch.argmin(total(full)))
    assert float(full["collision"][int(torch.argmin(total(full)))]) < 1.0     # a way around exists, and is taken


def test_deadline_cuts_the_rollout_and_still_commands() -> None:
    scene = make_scenario("room")
    planner = ActivePlanner(PlannerConfig(num_samples=16), CostConfig(), ComfortConfig(), scene,
                            make_learned_crowd(seeded_model(TINY), {}, grid27(), scene, RolloutConfig(**GAUSSIAN)))
    robot = scene.waypoints[0]
    obs = PlannerObservation(0.0, robot, np.zeros(2), 0.0, np.arange(2), robot + np.array([[2.0, 0.0], [0.0, 2.0]]),
                             np.array([[-1.0, 0.0], [0.0, -1.0]]), uniform(2, 27).numpy())
    result = planner.plan(obs, deadline=time.perf_counter() - 1.0)
    assert result.over_budget and result.steps_done == 1
    assert np.all(np.isfinite(result.command_mps)) and np.linalg.norm(result.command_mps) <= 1.5 + 1e-9


# ---- the stranger case -----------------------------------------------------------------------
def revealing_model(gain_mps: float = 0.5, speed_mps: float = 1.0) -> BehaviourModel:
    """A hand-set model: everyone walks straight on at `speed_mps`, and with anyone within d_H
    adds gain * max(0, 1 + P / 2): a person shows its P only when someone is near."""
    config = ModelConfig(state_hidden=4, ray_channels=1, ray_code_size=2, neighbour_hidden=2, latent_size=2,
                         head_hidden=2, filter_hidden=2)
    model = BehaviourModel(config).eval()
    with torch.no_grad():
        for p in model.parameters():
            p.zero_()
        count_feature = config.state_hidden + config.ray_code_size + 2 * config.neighbour_hidden
        model.fuse[0].weight[0, count_feature] = 1.0             # latent0 = neighbours / 8
        model.head_latent.weight[0, 0] = 16.0                    # 1 with a neighbour, ...
        model.head_latent.bias[0] = -1.0                         # ... -1 without
        model.head_phi.weight[0, 0] = 0.25                       # + P / 2 (phi is scaled by 2)
        model.head_rest[1].weight[0, 0] = 1.0
        model.head_rest[3].weight[0, 0] = gain_mps
        model.head_rest[3].bias[0] = speed_mps
    return model


def stranger_world(grid: torch.Tensor, spread_m: float) -> CrowdWorld:
    """Robot at (0, 6) heading down; a familiar person on the left, a stranger on the right."""
    familiar = torch.full((27,), math.log(0.03 / 26), dtype=torch.float64)
    familiar[int(torch.argmin((grid - grid.mean(0)).norm(dim=1)))] = math.log(0.97)
    log_beliefs = torch.stack([familiar, uniform(1, 27)[0]])
    return straight_world([[-spread_m, 0.0], [spread_m, 0.0]], [[0.0, 1.0], [0.0, 1.0]], [0.0, 6.0], [0.0, -1.0],
                          log_beliefs)


@pytest.mark.parametrize("which", ["constructed", "shipped"])
def test_information_term_prefers_passing_the_stranger(which) -> None:
    grid = grid27()
    assert float(grid[:, 0].abs().max()) < 2.0                  # the constructed model's gate needs |P| < 2
    if which == "shipped":
        loaded = shipped_model()
        if loaded is None:
            pytest.skip("no loadable shipped model")
        model, metadata = loaded
        config = RolloutConfig()
    else:
        model, metadata, config = revealing_model(gain_mps=1.0), {}, RolloutConfig(likelihood="gaussian", sigma_mps=0.1)
    scene = make_scenario("room")
    planner = ActivePlanner(PlannerConfig(), CostConfig(), ComfortConfig(), scene,
                            make_learned_crowd(model, metadata, grid, scene, config))
    if which == "constructed":
        world = stranger_world(grid, spread_m=6.5)              # 13 m apart: not each other's neighbours
        left, right = line_paths([0.0, 6.0], [[-2.5, 3.5], [2.5, 3.5]])
    else:   # the shipped model: probing is passing within about 1.2 m (ORCA's own spread is flat beyond 3 m)
        world = stranger_world(grid, spread_m=3.5)              # 7 m apart: not each other's neighbours
        left, right = line_paths([0.0, 6.0], [[-2.3, 2.0], [2.3, 2.0]])
    costs, _ = planner.score(world, torch.stack([left, right]), np.array([0.0, 3.5]), 1.0)
    assert costs["active"][1] < costs["active"][0]              # the stranger's side gains more information
    if which == "constructed":
        # among sampled candidates (goal straight ahead, between them) the best turns to the stranger
        paths = planner.sampler.sample(torch.tensor([0.0, 6.0]), torch.tensor([0.0, -1.0]), torch.tensor([0.0, 3.5]),
                                       None, torch.Generator().manual_seed(0)).paths
        costs, _ = planner.score(world, paths, np.array([0.0, 3.5]), 1.0)
        best = int(torch.argmin(sum(costs.values())))
        assert float(paths[best, -1, 0]) > 0.5
        assert float(costs["active"][best]) < -0.5


# ---- guards ----------------------------------------------------------------------------------
def fuzz_observations(rng: np.random.Generator, robot: np.ndarray, count: int):
    for step in range(count):
        n = int(rng.integers(0, 6))
        positions = robot + rng.normal(0.0, 1.5, (n, 2))
        if n:
            positions[0] = robot                                  # someone on top of the robot
        velocities = rng.normal(0.0, 1.0, (n, 2)) * rng.choice([0.0, 1.0, 10.0])
        yield PlannerObservation(step * DT_S, robot, rng.normal(0.0, 2.0, 2), float(rng.uniform(-3, 3)),
                                 np.arange(n), positions, velocities, np.log(rng.dirichlet(np.ones(27), n)).reshape(n, 27))


@pytest.mark.parametrize("selection", ["argmin", "mppi"])
def test_plan_never_commands_nan_or_over_the_limit(selection) -> None:
    scene = make_scenario("room")
    crowd = make_learned_crowd(seeded_model(TINY), {}, grid27(), scene, RolloutConfig(**GAUSSIAN))
    planner = ActivePlanner(PlannerConfig(num_samples=16, selection=selection), CostConfig(), ComfortConfig(), scene,
                            crowd)
    rng = np.random.default_rng(0)
    for robot in (scene.waypoints[0], np.array([17.9, 0.0])):        # in the open, and against a wall
        planner.reset()
        for obs in fuzz_observations(rng, robot, 6):
            result = planner.plan(obs)
            assert np.all(np.isfinite(result.command_mps)) and np.linalg.norm(result.command_mps) <= 1.5 + 1e-9
            assert np.isfinite(result.total_cost) and (result.best_index >= 0 or selection == "mppi")
            linear, yaw_rate = body_command(result.command_mps, obs.robot_yaw, planner.config)
            assert np.isclose(np.linalg.norm(linear), np.linalg.norm(result.command_mps)) and abs(yaw_rate) <= 2.0


def test_the_mppi_average_is_not_commanded_through_a_person() -> None:
    """A person walks head-on at the robot; the best candidates pass them on the left and on the
    right, and their average would pass within d_safe (0.77 m), so the best candidate is commanded."""
    scene = make_scenario("room")
    planner = ActivePlanner(PlannerConfig(mode="inactive", num_samples=64, selection="mppi", temperature=1.0),
                            CostConfig(), ComfortConfig(), scene, ConstantVelocityCrowd())
    planner.follow(np.array([[8.0, 0.0]]), 0.5)
    person, velocity = np.array([[4.0, 0.0]]), np.array([[-1.2, 0.0]])
    obs = PlannerObservation(0.0, np.zeros(2), np.array([1.4, 0.0]), 0.0, np.array([0]), person, velocity,
                             uniform(1, 27).numpy())
    result = planner.plan(obs)
    walking = person + velocity * (np.arange(len(result.best_path))[:, None] * DT_S)
    assert result.best_index >= 0
    assert np.linalg.norm(result.best_path - walking, axis=1).min() > 0.9
    free = ActivePlanner(PlannerConfig(mode="inactive", num_samples=64, selection="mppi"), CostConfig(), ComfortConfig(),
                         scene, ConstantVelocityCrowd())
    free.follow(np.array([[8.0, 0.0]]), 0.5)
    empty = PlannerObservation(0.0, np.zeros(2), np.array([1.0, 0.0]), 0.0, np.zeros(0, dtype=int), np.zeros((0, 2)),
                               np.zeros((0, 2)), np.zeros((0, 27)))
    assert free.plan(empty).best_index == -1       # nobody to run into: the average is commanded


def test_the_robot_never_closes_in_on_someone_already_within_the_safe_distance() -> None:
    """A person 0.7 m ahead walks away at 1.2 m/s toward the robot's goal: the plan, checked
    against their predicted motion, would follow them; if they turned back (a noisy walker) the
    two would meet, so the command keeps no component toward them."""
    scene = make_scenario("room")
    planner = ActivePlanner(PlannerConfig(mode="inactive"), CostConfig(), ComfortConfig(), scene,
                            ConstantVelocityCrowd())
    planner.follow(np.array([[8.0, 0.0]]), 0.5)
    obs = PlannerObservation(0.0, np.zeros(2), np.array([1.0, 0.0]), 0.0, np.array([0]), np.array([[0.7, 0.0]]),
                             np.array([[1.2, 0.0]]), uniform(1, 27).numpy())
    result = planner.plan(obs)
    assert result.first_action_mps[0] > 0.1            # the plan itself heads after them
    assert result.command_mps[0] <= 1e-9               # the command does not


def test_the_closing_guard_removes_only_what_closes_in() -> None:
    robot = torch.zeros(2, dtype=torch.float64)
    ahead, beside = torch.tensor([[0.5, 0.0]], dtype=torch.float64), torch.tensor([[0.0, 0.5]], dtype=torch.float64)
    command = torch.tensor([1.0, 1.0], dtype=torch.float64)

    def guard(v: torch.Tensor, humans: torch.Tensor, reach_m: float = 0.0) -> torch.Tensor:
        return no_closing_within(v, robot, humans, 0.9, 0.6, reach_m)

    torch.testing.assert_close(guard(command, ahead), torch.tensor([0.0, 1.0], dtype=torch.float64))
    assert float(guard(command, torch.cat([ahead, beside])).norm()) == 0.0   # a corner
    torch.testing.assert_close(guard(command, ahead * 4), command)            # 2 m away
    away = torch.tensor([-1.0, 0.2], dtype=torch.float64)
    torch.testing.assert_close(guard(away, ahead), away)                     # leaving


def test_the_closing_guard_leaves_no_step_for_a_lunging_person_to_complete_a_contact() -> None:
    """The contact it was built for: at 1.19 m a person lunged at 1.68 m/s while the robot closed at
    0.49 m/s. With a reach of 2.2 m/s the robot closes at most until one such step would only touch."""
    robot = torch.zeros(2, dtype=torch.float64)
    person = torch.tensor([[1.19, 0.0]], dtype=torch.float64)
    command = torch.tensor([0.49, 0.3], dtype=torch.float64)
    reach_m = 2.2 * DT_S
    guarded = no_closing_within(command, robot, person, 0.9, 0.6, reach_m)
    closing = float(guarded[0])
    assert closing == pytest.approx((1.19 - 0.6 - reach_m) / DT_S)           # 0.16 m/s of the 0.49
    assert 1.19 - closing * DT_S - 1.68 * DT_S > 0.6                          # the lunge no longer meets it
    assert float(guarded[1]) == pytest.approx(0.3)                            # sideways is untouched
    torch.testing.assert_close(no_closing_within(command, robot, person * 2, 0.9, 0.6, reach_m), command)  # 2.4 m
    assert float(no_closing_within(command, robot, person * 0.9, 0.9, 0.6, reach_m)[0]) == 0.0   # within reach: none


def test_the_evasive_step_leaves_the_course_of_a_person_running_at_the_robot() -> None:
    """The contact it was built for: a person 0.87 m away ran at the robot at 2.06 m/s while the robot
    backed off at 0.13 m/s; on those courses they meet within one step. Stepping aside keeps them apart."""
    robot, person = torch.zeros(2, dtype=torch.float64), torch.tensor([[0.87, 0.0]], dtype=torch.float64)
    velocity = torch.tensor([[-2.06, 0.0]], dtype=torch.float64)
    backing_off = torch.tensor([-0.13, 0.0], dtype=torch.float64)
    assert float(straight_clearance(backing_off[None], robot, person, velocity, DT_S)[0, 0]) < 0.6
    command, stepped = evasive_command(backing_off, robot, person, velocity, 0.6, 0.5, 1.5, make_scenario("room"))
    assert stepped and float(command.norm()) <= 1.5 + 1e-9
    assert float(straight_clearance(command[None], robot, person, velocity, 1.0)[0, 0]) > 0.6
    velocities = torch.stack([command, backing_off, torch.zeros(2, dtype=torch.float64)])
    closest = straight_clearance(velocities, robot, person, velocity, 0.5)[:, 0]
    assert closest[0] > closest[1] and closest[0] > closest[2]


def test_the_evasive_step_leaves_the_command_alone_when_no_course_meets_it() -> None:
    robot = torch.zeros(2, dtype=torch.float64)
    passing = torch.tensor([[2.0, 1.5]], dtype=torch.float64), torch.tensor([[-1.4, 0.0]], dtype=torch.float64)
    command = torch.tensor([0.8, 0.0], dtype=torch.float64)
    kept, stepped = evasive_command(command, robot, *passing, 0.6, 0.5, 1.5, make_scenario("room"))
    assert not stepped and torch.equal(kept, command)


def test_the_evasive_step_allows_for_a_walker_who_turns() -> None:
    """A person passing 1.3 m beside a standing robot at 1.8 m/s never meets it straight on; turned by 60
    degrees (2 sigma of the heading noise pi/6) they would within 0.5 s, and the robot steps aside."""
    robot, still = torch.zeros(2, dtype=torch.float64), torch.zeros(2, dtype=torch.float64)
    person, velocity = torch.tensor([[0.0, 1.3]], dtype=torch.float64), torch.tensor([[1.8, 0.0]], dtype=torch.float64)
    room = make_scenario("room")
    assert not evasive_command(still, robot, person, velocity, 0.6, 0.5, 1.5, room)[1]
    humans, courses = turned_courses(person, velocity, math.pi / 3)
    assert humans.shape == (3, 2) and torch.equal(humans[1], person[0])
    torch.testing.assert_close(courses[1], torch.tensor([0.9, -1.8 * math.sin(math.pi / 3)], dtype=torch.float64))
    command, stepped = evasive_command(still, robot, humans, courses, 0.6, 0.5, 1.5, room)
    assert stepped
    assert float(straight_clearance(command[None], robot, humans, courses, 0.5).min()) > 0.6
    assert turned_courses(person, velocity, 0.0)[1] is velocity


def test_the_evasive_step_stays_in_the_free_space() -> None:
    """Backed against the room's wall (x = 18 m) with a person running at the robot from inside, the
    step aside runs along the wall, not through it."""
    room = make_scenario("room")
    robot = torch.tensor([17.5, 0.0], dtype=torch.float64)
    person, velocity = torch.tensor([[16.0, 0.0]], dtype=torch.float64), torch.tensor([[2.2, 0.0]], dtype=torch.float64)
    command, stepped = evasive_command(torch.zeros(2, dtype=torch.float64), robot, person, velocity, 0.6, 0.5, 1.5, room)
    assert stepped
    course = (robot + torch.arange(1, 5, dtype=torch.float64)[:, None] * DT_S * command).numpy()
    assert bool(room.contains(course, 0.3).all())
    assert abs(float(command[1])) > abs(float(command[0]))      # along the wall
    assert float(straight_clearance(command[None], robot, person, velocity, 1.0)[0, 0]) > 0.6


def test_the_planner_steps_aside_only_for_a_course_that_meets_it() -> None:
    """Through `plan`: a person running at the standing robot from 1 m makes it step aside (`evaded`), and
    with `evade_within_s` 0 it does not."""
    model = shipped_model()
    if model is None:
        pytest.skip("no shipped model")
    net, metadata = model
    grid = grid27()
    crowd = make_learned_crowd(net, metadata, grid, make_scenario("room"), RolloutConfig())
    obs = PlannerObservation(stamp_s=1.0, robot_position=np.zeros(2), robot_velocity=np.zeros(2), robot_yaw=0.0,
                             ids=np.array([4]), positions=np.array([[1.0, 0.0]]), velocities=np.array([[-2.2, 0.0]]),
                             log_beliefs=uniform(1, len(grid)).numpy())
    results = {}
    for within_s in (0.5, 0.0):
        planner = ActivePlanner(PlannerConfig(evade_within_s=within_s), CostConfig(), ComfortConfig(),
                                make_scenario("room"), crowd)
        results[within_s] = planner.plan(obs)
    assert results[0.5].evaded and not results[0.0].evaded
    for wrong in (-0.1, math.nan):
        with pytest.raises(PlannerError, match="evade_within_s"):
            PlannerConfig(evade_within_s=wrong).validate()
        with pytest.raises(PlannerError, match="evade_turn_rad"):
            PlannerConfig(evade_turn_rad=wrong).validate()
    person, velocity = torch.tensor([[1.0, 0.0]], dtype=torch.float64), torch.tensor([[-2.2, 0.0]], dtype=torch.float64)
    command = torch.as_tensor(results[0.5].command_mps, dtype=torch.float64)
    assert float(straight_clearance(command[None], torch.zeros(2, dtype=torch.float64), person, velocity, 1.0)[0, 0]) > 0.6
    assert float(straight_clearance(torch.as_tensor(results[0.0].command_mps)[None], torch.zeros(2, dtype=torch.float64),
                                    person, velocity, 1.0)[0, 0]) < 0.6


@pytest.mark.parametrize("change,match", [
    (dict(positions=np.array([[np.nan, 0.0]])), "positions"),
    (dict(ids=np.array([1, 1]), positions=np.zeros((2, 2)), velocities=np.zeros((2, 2)), log_beliefs=np.zeros((2, 1))), "ids"),
    (dict(robot_velocity=np.array([np.inf, 0.0])), "robot_velocity"),
    (dict(log_beliefs=np.zeros((2, 1))), "log_beliefs"),
])
def test_bad_observations_are_refused(change, match) -> None:
    planner = ActivePlanner(PlannerConfig(num_samples=8), CostConfig(), ComfortConfig(), make_scenario("room"),
                            ConstantVelocityCrowd())
    good = dict(stamp_s=0.0, robot_position=np.zeros(2), robot_velocity=np.zeros(2), robot_yaw=0.0, ids=np.array([3]),
                positions=np.ones((1, 2)), velocities=np.zeros((1, 2)), log_beliefs=np.zeros((1, 1)))
    with pytest.raises(PlannerError, match=match):
        planner.plan(PlannerObservation(**{**good, **change}))
    planner.plan(PlannerObservation(**good))
    with pytest.raises(PlannerError, match="stamp"):
        planner.plan(PlannerObservation(**good))                 # the same stamp again


@pytest.mark.parametrize("which", ["tiny", "shipped"])
def test_nobody_in_view_still_moves_to_the_carrot(which) -> None:
    scene = make_scenario("ring")
    if which == "shipped":
        loaded = shipped_model()
        if loaded is None:
            pytest.skip("no loadable shipped model")
        crowd = make_learned_crowd(*loaded, grid27(), scene, RolloutConfig())
    else:       # an untrained NN_f would only add noise: plan without it
        crowd = make_learned_crowd(seeded_model(TINY), {}, grid27(), scene, RolloutConfig(**GAUSSIAN))
    # nobody expected either (expected_people 0): the carrot is the loop's, not a place to look for people
    planner = ActivePlanner(PlannerConfig(final_filter=which == "shipped"), CostConfig(), ComfortConfig(), scene, crowd,
                            CoverageConfig(expected_people=0.0))
    robot, velocity = scene.waypoints[0].astype(float), np.zeros(2)
    for step in range(8):
        obs = PlannerObservation(step * DT_S, robot, velocity, 0.0, np.zeros(0, dtype=int), np.zeros((0, 2)),
                                 np.zeros((0, 2)), np.zeros((0, 27)))
        result = planner.plan(obs)
        heading = (result.goal - robot) / np.linalg.norm(result.goal - robot)
        assert np.dot(result.command_mps, heading) > 0.9 * np.linalg.norm(result.command_mps)
        robot, velocity = robot + result.command_mps * DT_S, result.command_mps
    assert np.linalg.norm(velocity) > 1.0 and result.num_humans == 0


def test_same_seed_same_plan() -> None:
    scene = make_scenario("room")
    obs = PlannerObservation(0.0, scene.waypoints[0], np.array([0.5, 0.0]), 0.0, np.arange(2),
                             scene.waypoints[0] + np.array([[2.0, 1.0], [3.0, -1.0]]), np.array([[-1.0, 0.0], [0.0, 1.0]]),
                             uniform(2, 27).numpy())
    results = []
    for _ in range(2):
        crowd = make_learned_crowd(seeded_model(TINY), {}, grid27(), scene, RolloutConfig(**GAUSSIAN))
        results.append(ActivePlanner(PlannerConfig(num_samples=16), CostConfig(), ComfortConfig(), scene, crowd).plan(obs))
    np.testing.assert_array_equal(results[0].command_mps, results[1].command_mps)
    np.testing.assert_array_equal(results[0].candidate_costs, results[1].candidate_costs)


def test_the_chosen_curve_keeps_clear_of_a_person_in_the_way() -> None:
    """Someone stands on the straight line to the carrot: the plan goes round, outside d_safe."""
    scene = make_scenario("room")
    robot = scene.waypoints[0] + np.array([0.0, 0.5])
    carrots = LoopCarrot(scene.waypoints, 2.5, 0.8)
    goal = carrots.carrot(robot)
    person = robot + 0.6 * (goal - robot)
    obs = PlannerObservation(0.0, robot, np.zeros(2), 0.0, np.arange(1), person[None], np.zeros((1, 2)), np.zeros((1, 1)))
    planner = ActivePlanner(PlannerConfig(), CostConfig(), ComfortConfig(), scene, ConstantVelocityCrowd())
    result = planner.plan(obs)
    assert np.linalg.norm(result.best_path - person, axis=1).min() > 0.9
    assert np.linalg.norm(result.command_mps) > 0.2             # it still goes (from rest: C1 start)


def test_carrot_is_on_the_loop_and_never_farther_than_the_look_ahead() -> None:
    square = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    carrots = LoopCarrot(square, lookahead_m=2.5, tolerance_m=0.8)
    np.testing.assert_allclose(carrots.carrot(np.array([0.0, 0.0])), [2.5, 0.0])      # first waypoint passed
    np.testing.assert_allclose(carrots.carrot(np.array([9.0, 0.0])), [10.0, 1.5])     # around the corner
    assert carrots.loop.index == 1
    carrots.carrot(np.array([9.5, 0.0]))                                                # within tolerance: passed
    assert carrots.loop.index == 2
    far = carrots.carrot(np.array([5.0, 5.0]))                                        # off the loop
    assert np.linalg.norm(far - [5.0, 5.0]) <= 2.5 + 1e-9


# ---- safety ----------------------------------------------------------------------------------
SAFETY_STEPS = int(os.environ.get("PLANNER_SAFETY_STEPS", "250"))
SAFETY_SAMPLES = int(os.environ.get("PLANNER_SAFETY_SAMPLES", "32"))


def closed_loop_contacts(scenario: str, mode: str, steps: int, num_samples: int, seed: int = 0) -> tuple[float, int]:
    """Smallest robot-human centre distance and the number of contacts (<= 2 r) of an in-process run:
    ORCA humans, the estimator and the planner (the shipped model when it loads, else constant velocity)."""
    from crowd_sim_node.simulation import SimConfig, Simulation
    from personality_estimator.estimator import EstimatorConfig, Observation, PersonalityEstimator

    torch.set_num_threads(1)
    sim = Simulation(SimConfig(scenario=scenario, num_humans=30, seed=seed))
    loaded = shipped_model()
    scene = make_scenario(scenario)
    if loaded is not None:
        model, metadata = loaded
        estimator = PersonalityEstimator(EstimatorConfig(scenario=scenario), model=model, metadata=metadata)
        crowd = make_learned_crowd(model, metadata, torch.as_tensor(estimator.grid), scene, RolloutConfig())
    else:
        estimator = PersonalityEstimator(EstimatorConfig(scenario=scenario, **GAUSSIAN), model=seeded_model(TINY),
                                         metadata={})
        crowd = ConstantVelocityCrowd()
    planner = ActivePlanner(PlannerConfig(mode=mode, num_samples=num_samples, final_filter=loaded is not None,
                                          seed=seed), CostConfig(), ComfortConfig(), scene, crowd)
    closest, contacts = math.inf, 0
    for _ in range(steps):
        ids = sim.visible_humans()
        obs = Observation(sim.time_s, ids, sim.positions[ids].copy(), sim.velocities[ids].copy(),
                          sim.robot_position.copy(), sim.velocities[-1].copy())
        report = estimator.update(obs)
        log_beliefs = np.log(np.maximum(report.probabilities, 1e-300))
        if isinstance(crowd, ConstantVelocityCrowd):
            log_beliefs = np.zeros((len(ids), 1))
        result = planner.plan(PlannerObservation(sim.time_s, sim.robot_position.copy(), sim.velocities[-1].copy(),
                                                 sim.robot_yaw, ids, obs.positions, obs.velocities, log_beliefs))
        sim.step(*body_command(result.command_mps, sim.robot_yaw, planner.config))
        distance = np.linalg.norm(sim.positions[:-1] - sim.robot_position, axis=1)
        closest = min(closest, float(distance.min()))
        contacts += int((distance <= 0.6).sum())
    return closest, contacts


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["room", "ring"])
@pytest.mark.parametrize("mode", ["active", "inactive"])
def test_no_robot_human_contact_in_closed_loop(scenario, mode) -> None:
    """PLANNER_SAFETY_STEPS (default 250; the report's run uses 5000) steps at N = 30."""
    closest, contacts = closed_loop_contacts(scenario, mode, SAFETY_STEPS, SAFETY_SAMPLES)
    assert contacts == 0, f"closest approach {closest:.3f} m"
    assert closest > 0.6
