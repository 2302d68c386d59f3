"""Crowd prediction along K candidate robot curves, with tentative beliefs (torch).

`LearnedCrowd` rolls the crowd forward with the behaviour model, each human at its expected
personality phi_hat, the robot an agent moving along each candidate. Along the rollout it
runs the Bayesian update of every human's belief, taking the predicted action at phi_hat as
the observation and scoring it for all M personalities with the estimator's likelihood, so
each candidate ends with tentative beliefs b_{t+T_R}.

What is computed once, not K times (shapes: K candidates, T steps, N humans, M personalities):
- step 0: everyone's inputs are today's observations, the same in every candidate;
- a robot-free "nominal" rollout of all humans (world 0, batched with the candidates). A
  human stays on it, beliefs included, in a candidate until the candidate's robot comes
  within `reach_radius_m` of the human's nominal position; from that step t0 on, the pair
  (candidate, human) is predicted in the candidate's own world. With d_H + r (beyond it the
  robot is neither a neighbour nor hit by a ray) this is exact to first order: the error
  left is a human pushed by another human whom the robot pushed (measured by the benchmark);
- a human-human pair code (the neighbour GRU, most of the encoder's cost): in a candidate
  world it is taken from world 0 while both people's predicted velocities have stayed within
  `code_reuse_tolerance_mps` of their robot-free ones (0 = exact: at a human's first step in
  reach its history is still the robot-free one); the robot's own pair is always computed;
- the phi terms of the head's first layer (grid and phi_hat), and per subject the latent
  and ray terms shared by the phi_hat pass and the M scoring passes.
The step log-likelihoods are summed and folded into each belief with one `belief.update` at
the end: the product of the step likelihoods (the one belief floor, `belief.MIN_LOG_PROB`, then applies once).
Cheaper scoring (approximations, measured by the benchmark): `belief_stride` s > 1 scores a
pair's belief every s-th step from its t0, the log-likelihood weighted by the steps it stands
for; `belief_scoring = "linear"` replaces the M head passes per step by d mu / d phi (3
passes) and scores phi^j by the accumulated quadratic form -1/2 dphi^T F dphi (Gaussian:
F = sum_t J^T J / sigma^2), one belief update per pair at the end.

`ConstantVelocityCrowd` is the model-free stand-in (tests, and before the grid is known).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import torch
from personality_estimator import belief
from crowd_wiring.config import param
from personality_estimator.errors import ConfigError
from personality_estimator.estimator import LIKELIHOODS, EstimatorConfig, distance_bands, likelihood_scales
from personality_estimator.features import MIN_FACING_SPEED_MPS, NEIGHBOUR_CHANNELS
from personality_estimator.likelihood import (LIKELIHOOD_SCALES, RobotDistanceBands, banded_log_likelihood,
                                              banded_pairwise_divergence)
from personality_estimator.model import BehaviourModel, Encoding
from personality_estimator.scenarios import Scenario
from personality_estimator.units import BODY_RADIUS_M, D_H_M, D_R_M, DT_S, MAX_NEIGHBOURS, T_H

from .crowd_features import FeatureBuilder, SubjectInputs, WallSet, rotate_to_ego, rotate_to_world
from .errors import PlannerError
from .model_ops import HeadTerms, ModelOps

BELIEF_SCORINGS = ("exact", "linear")
INFORMATION_MEASURES = ("expected", "plugin")
# Pairwise-distance estimates of the expected information gain: the KL divergence gives the upper
# bound, the Bhattacharyya distance (a quarter of it between equal-covariance Gaussians) the lower.
INFORMATION_BOUNDS = {"upper": 1.0, "lower": 0.25}
FAR_AWAY_M = 1.0e5   # where world 0 parks its robot: beyond every range, so nobody perceives it


@dataclass(frozen=True)
class RolloutConfig:
    """How the learned crowd model is rolled out (field names double as planner-node ROS parameters)."""

    reach_radius_m: float = param(D_H_M + BODY_RADIUS_M, "a human stays on the robot-free prediction in a candidate until its robot comes this close (m); d_H + r is exact to first order, inf = exact")
    code_reuse_tolerance_mps: float = param(0.0, "reuse a robot-free human-human pair code in a candidate while both people's predicted velocities stay this close to their robot-free ones (m/s); 0 = exact")
    belief_scoring: str = param("exact", "tentative beliefs: 'exact' (all M personalities through the head) or 'linear' (d mu / d phi, 3 passes, Gaussian in phi)")
    information: str = param("expected", "C_active's measure: 'expected' (the expected information gain about each person's personality from the predicted actions, under the likelihood's noise, averaged over the belief's own hypotheses) or 'plugin' (the paper's: the entropy change after one noise-free observation at phi_hat)")
    sensing_range_m: float = param(D_R_M, "the expected information counts a person's predicted action only while they are this close to the candidate's robot (m): people who leave the sensor's range tell nothing")
    information_bound: str = param("lower", "expected information from the pairwise Bhattacharyya distances ('lower' bound) or KL divergences ('upper' bound) between the hypotheses' predictions")
    belief_stride: int = param(1, "score the tentative beliefs every this many rollout steps (1 = every step)")
    max_human_speed_mps: float = param(2.75, "predicted human speeds are capped here (the study's fastest ORCA agent, m/s)")
    likelihood: str = param("speed_heading", "tentative-belief likelihood: 'speed_heading' (Gaussian speed term: scoring noise-free predicted actions gives about the information expected under zero-mean noise), 'robust' (the estimator's; on noise-free actions its sharp Cauchy core overstates the information), 'gaussian' or 'cosine'")
    sigma_mps: float = param(0.0, "scale of the speed term (robust, speed_heading) or of the velocity error (gaussian), m/s; 0 = calibrated in the model file")
    alpha: float = param(0.0, "sharpness of the heading term (robust, speed_heading, cosine); 0 = calibrated in the model file")
    robot_distance_bands: bool = param(True, "widen the likelihood's scales by each predicted person's distance to the candidate's robot, by the model file's calibrated bands, as the estimator does: close probing is not credited with evidence the model cannot deliver")

    def validate(self) -> None:
        if self.likelihood not in LIKELIHOODS:
            raise PlannerError(f"likelihood: {self.likelihood!r} is not one of {', '.join(LIKELIHOODS)}")
        if self.belief_scoring not in BELIEF_SCORINGS:
            raise PlannerError(f"belief_scoring: {self.belief_scoring!r} is not one of {', '.join(BELIEF_SCORINGS)}")
        if self.information not in INFORMATION_MEASURES:
            raise PlannerError(f"information: {self.information!r} is not one of {', '.join(INFORMATION_MEASURES)}")
        if self.information_bound not in INFORMATION_BOUNDS:
            raise PlannerError(f"information_bound: {self.information_bound!r} is not one of {', '.join(INFORMATION_BOUNDS)}")
        if self.belief_stride < 1:
            raise PlannerError(f"belief_stride: must be >= 1, got {self.belief_stride}")
        for name in ("reach_radius_m", "max_human_speed_mps", "sensing_range_m"):
            if not getattr(self, name) > 0:
                raise PlannerError(f"{name}: must be > 0, got {getattr(self, name)}")
        for name in ("code_reuse_tolerance_mps", "sigma_mps", "alpha"):
            if not getattr(self, name) >= 0:
                raise PlannerError(f"{name}: must be >= 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class CrowdWorld:
    """The present as the planner sees it (map frame, SI). Humans are rows 0..N-1, the robot the last agent."""

    hist: torch.Tensor          # (T_H+1, N+1, 2) m, oldest first, float32
    velocities: torch.Tensor    # (N+1, 2) m/s, float32 (tracker twist; the robot's odometry)
    log_beliefs: torch.Tensor   # (N, M) float64

    @property
    def num_humans(self) -> int:
        return int(self.hist.shape[1]) - 1


@dataclass(frozen=True)
class CrowdPrediction:
    """The crowd in each candidate world."""

    paths: torch.Tensor                  # (K, T+1, N, 2) m, row 0 = now
    tentative_log_beliefs: torch.Tensor  # (K, N, M) float64, b_{t+T_R}
    affected: torch.Tensor               # (K, N) bool: predicted in the candidate's own world
    steps_done: int                      # T, or fewer when the deadline cut the rollout
    timings_s: dict[str, float] = field(default_factory=dict)
    expected_information: torch.Tensor | None = None   # (K, N) nats, I(phi_i; predicted actions), with information="expected"


class CrowdModel(Protocol):
    """Predicts the crowd along candidate robot paths; plugs into the planner."""

    def predict(self, world: CrowdWorld, robot_paths: torch.Tensor, deadline: float | None = None) -> CrowdPrediction:
        """Prediction for robot paths (K, T+1, 2); stop early past `deadline` (time.perf_counter)."""
        ...

    def final_action(self, world: CrowdWorld, action: torch.Tensor) -> torch.Tensor:
        """The robot's command (2,) m/s, map frame, from its planned first action (2,)."""
        ...


class ConstantVelocityCrowd:
    """Every human keeps its velocity; beliefs do not move (nothing is learned)."""

    def predict(self, world: CrowdWorld, robot_paths: torch.Tensor, deadline: float | None = None) -> CrowdPrediction:
        k, steps = robot_paths.shape[0], robot_paths.shape[1] - 1
        n = world.num_humans
        offsets = torch.arange(steps + 1, dtype=world.hist.dtype)[:, None, None] * DT_S
        paths = world.hist[-1, None, :n] + offsets * world.velocities[None, :n]               # (T+1, N, 2)
        return CrowdPrediction(paths.expand(k, -1, -1, -1), world.log_beliefs.expand(k, -1, -1),
                               torch.zeros(k, n, dtype=torch.bool), steps,
                               expected_information=torch.zeros(k, n, dtype=torch.float64))

    def final_action(self, world: CrowdWorld, action: torch.Tensor) -> torch.Tensor:
        return action


class _Timer:
    """Accumulates wall time per named phase (the profile the benchmark prints)."""

    def __init__(self) -> None:
        self.totals: dict[str, float] = {}
        self._last = time.perf_counter()

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.totals[name] = self.totals.get(name, 0.0) + now - self._last
        self._last = now


class LearnedCrowd:
    """The behaviour model as the planner's crowd predictor (see the module docstring)."""

    def __init__(self, model: BehaviourModel, grid: torch.Tensor, builder: FeatureBuilder, config: RolloutConfig,
                 scales: dict[str, float], bands: RobotDistanceBands | None = None) -> None:
        config.validate()
        for name in LIKELIHOOD_SCALES[config.likelihood]:
            if not scales.get(name, 0.0) > 0:
                raise PlannerError(f"likelihood scale {name} must be > 0, got {scales.get(name)}")
        grid = torch.as_tensor(grid, dtype=torch.float32)
        if grid.dim() != 2 or grid.shape[1] != 3 or len(grid) == 0:
            raise PlannerError(f"grid: need a (M, 3) array of personalities, got shape {tuple(grid.shape)}")
        self.model = model.eval()
        self.grid = grid
        self.builder = builder
        self.config = config
        self.scales = scales
        self.bands = bands
        self.ops = ModelOps(model, grid)

    @property
    def num_personalities(self) -> int:
        return int(self.grid.shape[0])

    @property
    def reuses_codes(self) -> bool:
        """False when the model no longer matches the split encoder (then every pair code is computed)."""
        return self.ops.split_encoder

    def phi_hat(self, log_beliefs: torch.Tensor) -> torch.Tensor:
        """Expected personality (N, 3) of each belief row."""
        return belief.expected_personality(log_beliefs, self.grid.double()).float()

    # ---- one batched model step ------------------------------------------------------------
    def _encode(self, inputs: SubjectInputs, n: int, cw: torch.Tensor, ci: torch.Tensor,
                reuse_ok: torch.Tensor | None) -> Encoding:
        """Encodings of [world-0 rows (humans 0..n-1), candidate rows (cw, ci)], reusing world-0 pair codes.

        A candidate subject's pair code with human j is taken from world 0 when world 0's
        subject i also has j as a neighbour and `reuse_ok` (K, N) holds for both i and j.
        """
        if not self.ops.split_encoder:
            return self.model.encode(inputs.state, inputs.rays, inputs.neighbours, inputs.neighbour_mask)
        ids = inputs.neighbour_ids
        reusable = torch.zeros_like(ids, dtype=torch.bool)
        source = torch.zeros_like(ids)
        if reuse_ok is not None and len(cw):
            candidate, nominal = ids[n:], ids[:n][ci]                                      # (S_c, K) agent ids
            human = (candidate >= 0) & (candidate < n)
            same = (candidate[:, :, None] == nominal[:, None, :]) & human[:, :, None]       # (S_c, K, K)
            ok = reuse_ok[cw, ci][:, None] & reuse_ok[cw[:, None], candidate.clamp(0, n - 1)]
            reusable[n:] = same.any(dim=-1) & ok
            source[n:] = ci[:, None] * MAX_NEIGHBOURS + same.to(torch.int8).argmax(dim=-1)
        sequences = inputs.neighbours.reshape(-1, T_H, NEIGHBOUR_CHANNELS)
        codes = sequences.new_zeros(len(sequences), self.model.config.neighbour_hidden)
        compute = ((ids >= 0) & ~reusable).reshape(-1)
        codes[compute] = self.ops.pair_codes(sequences[compute])
        reuse = reusable.reshape(-1)
        codes[reuse] = codes[source.reshape(-1)[reuse]]
        return self.ops.encode(inputs.state, inputs.rays, codes.reshape(*ids.shape, -1), inputs.neighbour_mask)

    def _velocities(self, terms: HeadTerms, inputs: SubjectInputs) -> torch.Tensor:
        """Map-frame velocities (S, 2) from the final actions at phi_hat, capped at the human speed limit."""
        speed = terms.mu.norm(dim=-1, keepdim=True)
        capped = terms.mu * (self.config.max_human_speed_mps / speed.clamp(min=1e-9)).clamp(max=1.0)
        return rotate_to_world(capped, inputs.facing)

    def _scores(self, terms: HeadTerms, divergence: bool, distance: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Exact scores (S, M) of the action at phi_hat against every personality's prediction, and
        with `divergence` the pairwise divergences (S, M, M) between the personalities' predictions;
        each row under the scales of its distance to the robot (S,) m."""
        predicted = self.ops.predict_all(terms)
        log_likelihood = banded_log_likelihood(self.config.likelihood, terms.mu, predicted, self.scales, self.bands,
                                               distance).double()
        if not divergence:
            return log_likelihood, None
        return log_likelihood, banded_pairwise_divergence(self.config.likelihood, predicted, self.scales, self.bands,
                                                          distance)

    def _information(self, terms: HeadTerms, phi_term: torch.Tensor, distance: torch.Tensor) -> torch.Tensor:
        """Linearised scoring: F (S, 3, 3) with log-likelihood(phi) ~ -1/2 (phi - phi_hat)^T F (phi - phi_hat),
        each row under the scales of its distance to the robot (S,) m."""
        jacobian = self.ops.jacobian(terms, phi_term).double()                               # (S, 2, 3)
        speed_ratio, alpha_ratio = (self.bands.ratios(distance) if self.bands is not None else
                                    (torch.ones(len(distance), dtype=torch.float64),) * 2)
        speed_weight = (1.0 / speed_ratio.square())[:, None, None]
        if self.config.likelihood == "gaussian":
            return speed_weight * (jacobian.transpose(1, 2) @ jacobian) / self.scales["sigma_mps"] ** 2
        mu = terms.mu.double()
        speed: torch.Tensor = mu.norm(dim=-1)   # Tensor.norm carries no return type
        unit = mu / speed.clamp(min=1e-12)[:, None]
        along = unit[:, None, :] @ jacobian                                                  # (S, 1, 3) d|mu| / d phi
        # Cosine loss to second order: only the turn of the action counts, scaled by 1/|mu|^2.
        across = jacobian - unit[:, :, None] * along
        weight = torch.where(speed >= MIN_FACING_SPEED_MPS, self.scales["alpha"] / speed.clamp(min=1e-12) ** 2, 0.0)
        information = (weight / alpha_ratio)[:, None, None] * (across.transpose(1, 2) @ across)
        if self.config.likelihood == "speed_heading":
            information = information + speed_weight * (along.transpose(1, 2) @ along) / self.scales["sigma_speed_mps"] ** 2
        elif self.config.likelihood == "robust":   # the Cauchy term's curvature at zero error: 2 weight / s^2
            curvature = 2.0 * self.scales["weight"] / self.scales["robust_speed_scale_mps"] ** 2
            information = information + curvature * speed_weight * (along.transpose(1, 2) @ along)
        return information

    # ---- the rollout -------------------------------------------------------------------------
    @torch.inference_mode()
    def predict(self, world: CrowdWorld, robot_paths: torch.Tensor, deadline: float | None = None) -> CrowdPrediction:
        timer = _Timer()
        k, steps = int(robot_paths.shape[0]), int(robot_paths.shape[1]) - 1
        n, m = world.num_humans, self.num_personalities
        if n == 0:
            return CrowdPrediction(torch.zeros(k, steps + 1, 0, 2), torch.zeros(k, 0, m, dtype=torch.float64),
                                   torch.zeros(k, 0, dtype=torch.bool), steps)
        if world.log_beliefs.shape != (n, m):
            raise PlannerError(f"log_beliefs must be (N={n}, M={m}), got {tuple(world.log_beliefs.shape)}")
        config = self.config
        phi_hat = self.phi_hat(world.log_beliefs)
        phi_term = self.model.head_phi(phi_hat * self.model.config.phi_scale)                   # (N, h)
        everyone = torch.arange(n)
        nominal_rows = torch.zeros(n, dtype=torch.long)

        # World 0 is the robot-free nominal (its robot parked out of everyone's range after
        # step 0, which is the same in every candidate: today's inputs, robot included);
        # worlds 1..K are the candidates. Every human starts on the nominal.
        worlds = torch.empty(1 + k, T_H + 1 + steps, n + 1, 2)
        worlds[:, : T_H + 1] = world.hist
        worlds[0, T_H + 1 :, n] = FAR_AWAY_M
        worlds[1:, T_H + 1 :, n] = robot_paths[:, 1:].to(worlds.dtype)
        robot = robot_paths.to(worlds.dtype)

        # Beliefs as summed log-likelihoods (the product of the step likelihoods), one Bayesian
        # update at the end: the nominal's running sum, and each pair's from its t0 on.
        nominal_sum = torch.zeros(n, m, dtype=torch.float64)
        pair_sum = torch.zeros(k, n, m, dtype=torch.float64)
        information = torch.zeros(k, n, 3, 3, dtype=torch.float64) if config.belief_scoring == "linear" else None
        # The expected information: divergences D_ij between the personalities' predicted actions,
        # summed over the steps a candidate's robot can see the person (independent observations
        # add their KL); the nominal's per step, a pair's own from its t0 on.
        expected = config.information == "expected"
        nominal_divergence = torch.zeros(steps, n, m, m) if expected else None
        pair_divergence = torch.zeros(k, n, m, m) if expected else None
        visible = torch.zeros(k, steps, n, dtype=torch.bool)       # filled only for the expected information
        information_seen = torch.zeros(k, n, 3, 3, dtype=torch.float64) if information is not None and expected else None
        first = torch.full((k, n), steps)                 # step from which (candidate, human) has its own world
        deviation = torch.zeros(k, n)                      # running max |v - v_nominal| (m/s)
        steps_done = steps
        for t in range(steps):
            if deadline is not None and t > 0 and time.perf_counter() > deadline:
                steps_done = t
                self._extrapolate(worlds, t, steps, n)
                break
            if t > 0:   # the gate: the candidate's robot within reach of the human's nominal position
                gap = (robot[:, t, None] - worlds[0, T_H + t, None, :n]).norm(dim=-1)           # (K, N)
                starting = (first == steps) & (gap <= config.reach_radius_m)
                if bool(starting.any()):
                    first[starting] = t
                    pair_sum[starting] = nominal_sum.expand(k, n, m)[starting]
            cw, ci = (first <= t).nonzero(as_tuple=True)
            w, i = torch.cat([nominal_rows, cw + 1]), torch.cat([everyone, ci])
            velocity = (worlds[w, T_H + t, i] - worlds[w, T_H + t - 1, i]) / DT_S if t else world.velocities[:n]
            inputs = self.builder.build(worlds, t, velocity, w, i)
            robot_distance = (worlds[w, T_H + t, i] - worlds[w, T_H + t, n]).norm(dim=-1)          # (S,) m
            timer.lap("features")
            encoding = self._encode(inputs, n, cw, ci, deviation <= config.code_reuse_tolerance_mps)
            terms = self.ops.heads(encoding, phi_term[i])
            moved = worlds[w, T_H + t, i] + self._velocities(terms, inputs) * DT_S
            worlds[:, T_H + t + 1, :n] = moved[:n]
            worlds[w[n:], T_H + t + 1, i[n:]] = moved[n:]
            step_velocity = worlds[:, T_H + t + 1, :n] - worlds[:, T_H + t, :n]
            deviation = torch.maximum(deviation, (step_velocity[1:] - step_velocity[:1]).norm(dim=-1) / DT_S)
            if expected:
                visible[:, t] = (worlds[1:, T_H + t + 1, :n] - robot[:, t + 1, None]).norm(dim=-1) <= config.sensing_range_m
            timer.lap("model")

            scored = ((t - first[cw, ci]) % config.belief_stride == 0).nonzero(as_tuple=True)[0]
            pairs, weight = (cw[scored], ci[scored]), min(config.belief_stride, steps - t)
            if information is None:
                rows = torch.cat([everyone, n + scored])
                log_likelihood, divergence = self._scores(_rows(terms, rows), expected, robot_distance[rows])
                pair_sum[pairs] += weight * log_likelihood[n:]
                if pair_divergence is not None and divergence is not None:   # both come with `expected`
                    pair_divergence[pairs] += (weight * visible[:, t][pairs])[:, None, None] * divergence[n:]
            else:
                log_likelihood, divergence = self._scores(_rows(terms, everyone), expected, robot_distance[:n])
                step_information = weight * self._information(_rows(terms, n + scored), phi_term[ci[scored]],
                                                              robot_distance[n + scored])
                information[pairs] += step_information
                if information_seen is not None:
                    information_seen[pairs] += visible[:, t][pairs][:, None, None] * step_information
            nominal_sum += log_likelihood[:n]
            if nominal_divergence is not None and divergence is not None:   # both come with `expected`
                nominal_divergence[t] = divergence[:n]
            timer.lap("score")
        affected = first < steps
        if information is not None:
            offset = self.grid.double()[None] - phi_hat.double()[:, None]                       # (N, M, 3)
            pair_sum -= 0.5 * torch.einsum("nmx,knxy,nmy->knm", offset, information, offset)
            # The linearised law: D_ij = 1/2 (phi_i - phi_j)^T F (phi_i - phi_j) (both arrays come with `expected`).
            if information_seen is not None and pair_divergence is not None:
                apart = self.grid.double()[:, None] - self.grid.double()[None]                  # (M, M, 3)
                pair_divergence += 0.5 * torch.einsum("ijx,knxy,ijy->knij", apart, information_seen, apart).float()
        summed = torch.where(affected[..., None], pair_sum, nominal_sum.expand(k, n, m))
        tentative = belief.update(world.log_beliefs.expand(k, n, m), summed)
        expected_information = None
        if pair_divergence is not None:
            before = visible & (torch.arange(steps)[None, :, None] < first[:, None, :])       # (K, T, N) nominal steps seen
            divergence = pair_divergence + torch.einsum("ktn,tnij->knij", before.float(), nominal_divergence)
            expected_information = belief.expected_information(
                world.log_beliefs.expand(k, n, m), INFORMATION_BOUNDS[config.information_bound] * divergence.double())
        timer.lap("score")
        return CrowdPrediction(worlds[1:, T_H:, :n], tentative, affected, steps_done, timer.totals,
                               expected_information)

    @staticmethod
    def _extrapolate(worlds: torch.Tensor, t: int, steps: int, n: int) -> None:
        """After a deadline cut at step t: everyone keeps their last predicted velocity."""
        for s in range(t, steps):
            worlds[:, T_H + s + 1, :n] = 2 * worlds[:, T_H + s, :n] - worlds[:, T_H + s - 1, :n]

    @torch.inference_mode()
    def final_action(self, world: CrowdWorld, action: torch.Tensor) -> torch.Tensor:
        """NN_f on the robot's first action with the robot's own rays (the paper's last step)."""
        n = world.num_humans
        inputs = self.builder.build(world.hist[None].contiguous(), 0, world.velocities[n:],
                                    torch.zeros(1, dtype=torch.long), torch.tensor([n]))
        ray_code = self.model.encode_rays(inputs.rays)
        mu = self.model.final(ray_code, rotate_to_ego(action.float()[None], inputs.facing))
        out = rotate_to_world(mu, inputs.facing)[0].to(action.dtype)
        return out if bool(torch.isfinite(out).all()) else action


def _rows(terms: HeadTerms, rows: torch.Tensor) -> HeadTerms:
    return HeadTerms(terms.latent_term[rows], terms.ray_term[rows], terms.mu[rows])


def make_learned_crowd(model: BehaviourModel, metadata: dict[str, Any], grid: torch.Tensor, scenario: Scenario,
                       config: RolloutConfig) -> "LearnedCrowd":
    """The learned crowd predictor in `scenario`'s walls, with the estimator's likelihood-scale rule.

    Raises PlannerError when a scale is 0 (= calibrated) and the model file has no calibration.
    """
    config.validate()
    try:
        scales = likelihood_scales(EstimatorConfig(likelihood=config.likelihood, sigma_mps=config.sigma_mps,
                                                   alpha=config.alpha), metadata)
        bands = distance_bands(config.robot_distance_bands, metadata)
    except ConfigError as err:
        raise PlannerError(str(err)) from err
    return LearnedCrowd(model, grid, FeatureBuilder(WallSet.from_polygons(scenario.polygons)), config, scales, bands)


def uniform_log_beliefs(num_humans: int, num_personalities: int) -> torch.Tensor:
    """(N, M) uniform log-beliefs (a track the estimator has not reported yet)."""
    return torch.full((num_humans, num_personalities), -math.log(num_personalities), dtype=torch.float64)
