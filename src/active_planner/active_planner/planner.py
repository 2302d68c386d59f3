"""The active information-gathering planner (sampling MPC over Bezier curves), ROS-free.

One step (`ActivePlanner.plan`): sample K curves from the robot's state toward a carrot on
the waypoint loop or a pose or path goal (`goals`; for a differential base each curve becomes
the motion the unicycle makes tracking it, `drive`), keep K_f finalists by model-free costs
and a lower bound of the full cost (`finalist_rows`), predict the crowd and its tentative beliefs along each finalist
(`rollout`), score them (`costs`), take the lowest-cost curve (or the MPPI average), pass its
first action through NN_f with the robot's own rays, and return everything as a `PlanResult`.
The rollout is most of a step's time and grows with the candidates, so the screen cuts the
step about 3x at K = 64, K_f = 16 (benchmarks/bench_planner.py measures the choice against
rolling out all K).
Modes: active (w_active), inactive (w_active = 0, the same code path) and comfort
(w_active adapted by `comfort.ComfortSchedule`).

Explicit state between steps, as in MPC: the previous curve (warm start), the waypoint
index (or the path being followed), the comfort m_r, the track histories and the seeded
torch.Generator.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
import torch
from personality_estimator.features import to_world
from personality_estimator.resample import SampledHistories
from personality_estimator.scenarios import Scenario
from personality_estimator.units import BODY_RADIUS_M, D_H_M, DT_S

from personality_estimator import belief

from .bezier import BRAKE_ROW, BezierSampler
from .comfort import ComfortConfig, ComfortSchedule
from .costs import CostInputs, CostTerm, CoverageCost, InformationGainCost, evaluate_terms
from .coverage import CoverageConfig, CoverageMap
from .drive import CommandLimits, DriveConfig, unicycle_paths
from .errors import PlannerError
from .goals import Carrot, LoopCarrot, PathCarrot, bounded
from .rollout import CrowdModel, CrowdPrediction, CrowdWorld
from .seek import SeekConfig, Seeker
from .planner_io import FIXED_ROWS, CostConfig, PlannerConfig, PlannerObservation, PlanResult, body_command

SCREEN_REACH_M = D_H_M + BODY_RADIUS_M                     # a human farther from a candidate is not affected by it
SAFETY_TERMS = ("collision", "walls")   # the MPPI average is commanded only when it is no worse in these
EVADE_MARGIN_M = 0.1     # the evasive step keeps straight courses this far beyond contact
EVADE_DIRECTIONS = 24    # headings of the evasive step's velocities


class ActivePlanner:
    """Sampling MPC with predicted tentative beliefs (shapes: K candidates, T steps, N humans, M personalities)."""

    def __init__(self, config: PlannerConfig, costs: CostConfig, comfort: ComfortConfig, scenario: Scenario,
                 crowd: CrowdModel, coverage: CoverageConfig = CoverageConfig(),
                 drive: DriveConfig = DriveConfig(), seek: SeekConfig = SeekConfig()) -> None:
        config.validate()
        drive.validate()
        self.drive = drive
        self.limits = CommandLimits(config.max_speed_mps, config.max_yaw_rate_rps, drive.max_linear_accel_mps2,
                                    drive.max_angular_accel_rps2)
        self.config = config
        self.cost_config = costs
        self.coverage_config = coverage
        self.use_world(scenario)
        self.crowd = crowd
        self.sampler = BezierSampler(config.num_samples, config.horizon_steps, DT_S, config.bezier_degree,
                                     config.max_speed_mps, config.sample_spread)
        self.comfort = ComfortSchedule(comfort)
        self.seeker = Seeker(seek, config.max_speed_mps)
        self.generator = torch.Generator().manual_seed(config.seed)
        # A map or the open world has no patrol loop: the goal then comes from `follow`.
        self.carrots: Carrot | None = (LoopCarrot(scenario.waypoints, config.carrot_lookahead_m,
                                                  config.waypoint_tolerance_m) if len(scenario.waypoints) else None)
        self.histories = SampledHistories(config.max_gap_s)   # plans may come at any rate
        self.previous: torch.Tensor | None = None      # last chosen control points (warm start)
        self._stamp = -math.inf

    def use_world(self, scenario: Scenario) -> None:
        """Keep clear of `scenario`'s walls from the next plan on (e.g. a map that just arrived); the
        caller rebuilds a learned crowd, whose rays need them too (make_learned_crowd)."""
        self.scenario = scenario
        self.terms = self.cost_config.terms(scenario)
        self.coverage = CoverageMap(scenario, self.coverage_config)

    def reset(self) -> None:
        """Forget the warm start, the tracks and the comfort state (a new run)."""
        self.previous, self._stamp = None, -math.inf
        self.histories = SampledHistories(self.config.max_gap_s)
        self.comfort.reset()
        self.seeker.reset()
        self.coverage.reset()

    def follow(self, points: np.ndarray, goal_tolerance_m: float) -> None:
        """Go along the open path (P, 2) from now on, and hold at its end (a pose goal is a path of one)."""
        self.carrots = PathCarrot(points, self.config.carrot_lookahead_m, self.config.waypoint_tolerance_m,
                                  goal_tolerance_m)

    def arrived(self, position: np.ndarray) -> bool:
        """Whether the robot at `position` has reached the end of its path (never on the patrol loop)."""
        return self.carrots is not None and self.carrots.arrived(np.asarray(position, dtype=float))

    # ---- one step --------------------------------------------------------------------------
    def plan(self, obs: PlannerObservation, deadline: float | None = None) -> PlanResult:
        """Plan one step; past `deadline` (time.perf_counter) the rollout stops and the best so far is used.

        Raises PlannerError (and changes nothing) on a malformed observation.
        """
        start = time.perf_counter()
        ids = self._check(obs)
        if self.carrots is None:
            raise PlannerError(f"no goal: {self.scenario.name} has no patrol loop; give a goal (follow)")
        self.histories.update(obs.stamp_s, ids, np.asarray(obs.positions, dtype=float), np.asarray(obs.robot_position, dtype=float))
        self._stamp = obs.stamp_s
        if self.coverage.config.w_coverage > 0 or self._explores():   # else no map work on the hot path
            self.coverage.update(obs.stamp_s, np.asarray(obs.robot_position, dtype=float), ids, obs.positions,
                                 obs.velocities, self.seeker.worth_finding(np.asarray(obs.log_beliefs, dtype=float)))
        hist, velocities = self.histories.arrays(ids, np.asarray(obs.velocities, dtype=float).reshape(-1, 2),
                                                 np.asarray(obs.robot_velocity, dtype=float))
        world = CrowdWorld(torch.as_tensor(hist, dtype=torch.float32), torch.as_tensor(velocities, dtype=torch.float32),
                           torch.as_tensor(np.asarray(obs.log_beliefs, dtype=np.float64)))
        position = np.asarray(obs.robot_position, dtype=float)
        goal, sought = self._goal(obs, ids, position)
        exploring = self.seeker.exploring and sought == -1
        w_active = self._w_active(obs, ids, position)
        timings = {"prepare": time.perf_counter() - start}

        mark = time.perf_counter()
        candidates = self.sampler.sample(torch.as_tensor(position), torch.as_tensor(obs.robot_velocity, dtype=torch.float64),
                                         torch.as_tensor(goal), self.previous, self.generator)
        paths = candidates.paths
        if self.drive.drive == "differential":   # cost what the unicycle base will do, not the curve it tracks
            paths, _ = self._unicycle(obs, paths)
        timings["sample"] = time.perf_counter() - mark
        costs, prediction = self.score(world, paths, goal, w_active, deadline, timings)

        mark = time.perf_counter()
        total = torch.nan_to_num(sum(costs.values()), nan=torch.inf, posinf=torch.inf)  # type: ignore[arg-type]
        if not bool(torch.isfinite(total).any()):
            total = torch.zeros_like(total)
            total[BRAKE_ROW] = -1.0                # nothing scores: brake
        best = int(torch.argmin(total))
        control_points = candidates.control_points[best]
        chosen = {name: float(torch.nan_to_num(c[best], posinf=0.0)) for name, c in costs.items()}
        if self.config.selection == "mppi":
            average = self._mppi_average(obs, world, candidates.control_points, total, chosen, goal, w_active,
                                         deadline)
            if average is not None:
                best, (control_points, chosen) = -1, average
        path = self.sampler.evaluate(control_points[None])[0]
        first_action = (path[1] - path[0]) / DT_S
        command = self._command(world, first_action, prediction)
        evaded = False
        if self.drive.drive == "differential":
            path = self._unicycle(obs, path[None])[0][0]
            # The base tracks the commanded step's end (the chosen curve's next point unless NN_f moved it).
            step_end = torch.as_tensor(np.stack([position, position + command * DT_S]))
            moved, controls = self._unicycle(obs, step_end[None])
            command = ((moved[0, 1] - moved[0, 0]) / DT_S).numpy()
            body, yaw_rate = np.array([float(controls[0, 0, 0]), 0.0]), float(controls[0, 0, 1])
            if world.num_humans and self._closes_in(world, command):   # the base cannot slide sideways: turn in place
                command, body = np.zeros(2), np.zeros(2)
        else:
            command, evaded = self._evaded(world, command)
            body, yaw_rate = body_command(command, obs.robot_yaw, self.config)
        self.previous = control_points
        timings["select"] = time.perf_counter() - mark
        timings["total"] = time.perf_counter() - start
        return PlanResult(
            stamp_s=obs.stamp_s, command_mps=command, body_velocity_mps=body, yaw_rate_rps=yaw_rate,
            first_action_mps=first_action.numpy(), best_index=best,
            best_control_points=control_points.numpy(), best_path=path.numpy(), goal=goal, costs=chosen,
            total_cost=sum(chosen.values()), candidate_paths=paths.numpy(), candidate_costs=total.numpy(),
            w_active=w_active, num_humans=len(ids), num_affected=int(prediction.affected.any(dim=0).sum()),
            steps_done=prediction.steps_done, over_budget=prediction.steps_done < self.config.horizon_steps,
            timings_s=timings, sought_id=sought, exploring=exploring, evaded=evaded)

    def score(self, world: CrowdWorld, robot_paths: torch.Tensor, goal: np.ndarray, w_active: float,
              deadline: float | None = None, timings: dict[str, float] | None = None,
              ) -> tuple[dict[str, torch.Tensor], CrowdPrediction]:
        """Weighted cost (K,) per term of robot paths (K, T+1, 2), and the crowd prediction behind them.

        With `finalists` K_f < K the learned-crowd rollout runs in batches of K_f: the first
        batch from `finalist_rows`, then, while some other candidate's model-free cost plus the
        best candidate's C_active is below the best full cost (the model foresaw trouble the
        model-free screen did not), the K_f most promising of those. Candidates never rolled
        out cost inf; the prediction covers the rolled-out ones in row order.
        """
        timings = {} if timings is None else timings
        k, n, steps = len(robot_paths), world.num_humans, robot_paths.shape[1] - 1
        offsets = torch.arange(steps + 1, dtype=torch.float64)[:, None, None] * DT_S
        walking_on = world.hist[-1, :n].double() + offsets * world.velocities[:n].double()        # (T+1, N, 2)
        goal_t = torch.as_tensor(goal, dtype=torch.float64)
        terms = [self._weighted(t, w_active) for t in self.terms]
        unseen = (self.coverage.value(robot_paths, self.seeker.stranger_nats(world.log_beliefs.shape[-1]))
                  if w_active > 0 and self.coverage.config.w_coverage > 0 else None)
        mark = time.perf_counter()
        model_free, rows = self.finalist_rows(world, robot_paths, goal_t, walking_on, w_active, unseen)
        timings["screen"] = time.perf_counter() - mark
        costs = {t.name: torch.full((k,), torch.inf, dtype=torch.float64) for t in terms if t.enabled}
        rolled = torch.zeros(k, dtype=torch.bool)
        batches: list[tuple[torch.Tensor, CrowdPrediction]] = []
        timings["rollout"] = timings["costs"] = 0.0
        while len(rows):
            mark = time.perf_counter()
            prediction = self.crowd.predict(world, robot_paths[rows], deadline)
            timings["rollout"] += time.perf_counter() - mark
            for name, value in prediction.timings_s.items():
                timings[f"rollout.{name}"] = timings.get(f"rollout.{name}", 0.0) + value
            mark = time.perf_counter()
            inputs = CostInputs(robot_paths[rows], prediction.paths, world.log_beliefs,
                                prediction.tentative_log_beliefs, goal_t, walking_on, prediction.expected_information,
                                None if unseen is None else unseen[rows])
            for name, cost in evaluate_terms(terms, inputs).items():
                costs[name][rows] = cost.double()
            rolled[rows] = True
            batches.append((rows, prediction))
            timings["costs"] += time.perf_counter() - mark
            late = deadline is not None and time.perf_counter() > deadline
            rows = self._refinement_rows(costs, rolled, model_free, late or prediction.steps_done < steps)
        timings["batches"] = float(len(batches))
        return costs, _merge(batches)

    def _mppi_average(self, obs: PlannerObservation, world: CrowdWorld, control_points: torch.Tensor,
                      total: torch.Tensor, best_costs: dict[str, float], goal: np.ndarray, w_active: float,
                      deadline: float | None) -> tuple[torch.Tensor, dict[str, float]] | None:
        """The exp(-C/temperature)-weighted average of the candidates' control points and its own
        costs, scored like any candidate; None when its collision or wall cost is above the best
        candidate's (the average of a pass on the left and one on the right can go through the
        person between them)."""
        weights = torch.nan_to_num(torch.softmax(-(total - total.min()) / self.config.temperature, dim=0))
        average = (weights[:, None, None] * control_points).sum(0)
        path = self.sampler.evaluate(average[None])
        if self.drive.drive == "differential":
            path, _ = self._unicycle(obs, path)
        costs, _ = self.score(world, path, goal, w_active, deadline)
        own = {name: float(torch.nan_to_num(c[0], nan=torch.inf)) for name, c in costs.items()}
        safe = all(own[name] <= best_costs[name] + 1e-9 for name in SAFETY_TERMS if name in own)
        return (average, own) if safe and math.isfinite(sum(own.values())) else None

    def _weighted(self, term: CostTerm, w_active: float) -> CostTerm:
        """The term with this step's weight: C_active at w_active, C_cover at w_active * w_coverage."""
        if isinstance(term, InformationGainCost):
            return replace(term, weight=w_active)
        if isinstance(term, CoverageCost):
            return replace(term, weight=w_active * self.coverage.config.w_coverage)
        return term

    def finalist_rows(self, world: CrowdWorld, robot_paths: torch.Tensor, goal: torch.Tensor,
                      walking_on: torch.Tensor, w_active: float,
                      unseen: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(model-free cost (K,), rows (sorted) of the rollout's first batch): all, or the fixed three,
        then the lowest model-free costs, then the lowest bounds (the share `finalists_by_bound`).

        Model-free cost: goal, walls and collision with everyone walking on. With the
        constant-velocity guard C_coll takes the nearer of two distances, so the full C_coll is
        at least this one. Bound: the model-free cost less w_active times the present entropy
        of every human the candidate reaches (an entropy cannot fall below 0, and the beliefs
        of humans it does not reach are the same in every candidate), a lower bound of the full
        cost that credits candidates passing uncertain people. Reach: within d_H + r of the
        human's constant-velocity path.
        """
        config, k, n = self.config, len(robot_paths), world.num_humans
        if not 0 < config.finalists < k:
            return torch.zeros(k, dtype=torch.float64), torch.arange(k)
        inputs = CostInputs(robot_paths, walking_on.expand(k, -1, -1, -1), world.log_beliefs,
                            world.log_beliefs.expand(k, n, -1), goal, walking_on, unseen_information=unseen)
        model_free_terms = [self._weighted(t, w_active) for t in self.terms if not isinstance(t, InformationGainCost)]
        model_free = torch.nan_to_num(sum(evaluate_terms(model_free_terms, inputs).values()),  # type: ignore[arg-type]
                                      nan=torch.inf)
        bound = model_free
        if n and w_active > 0:
            gap = (robot_paths[:, 1:, None].double() - walking_on[None, 1:]).norm(dim=-1)        # (K, T, N)
            reached = (gap <= SCREEN_REACH_M).any(dim=1)                                        # (K, N)
            bound = model_free - w_active * (reached * belief.entropy(world.log_beliefs.double())).sum(dim=-1)
        chosen = list(FIXED_ROWS)
        by_cost = round((config.finalists - len(chosen)) * (1.0 - config.finalists_by_bound)) + len(chosen)
        for ranking, size in ((model_free, by_cost), (bound, config.finalists)):
            for row in torch.argsort(torch.nan_to_num(ranking, nan=torch.inf)).tolist():
                if len(chosen) >= size:
                    break
                if row not in chosen:
                    chosen.append(row)
        return model_free, torch.sort(torch.tensor(chosen)).values

    def _refinement_rows(self, costs: dict[str, torch.Tensor], rolled: torch.Tensor, model_free: torch.Tensor,
                         cut: bool) -> torch.Tensor:
        """The next batch: candidates not rolled out whose model-free cost plus the best candidate's
        C_active is below the best full cost, i.e. the best paid for trouble the screen did not
        see (exact in inactive mode; none once the deadline is past)."""
        if cut or bool(rolled.all()):
            return torch.zeros(0, dtype=torch.long)
        total = torch.nan_to_num(sum(costs.values()), nan=torch.inf)      # type: ignore[arg-type]
        best = int(torch.argmin(total))
        optimistic = model_free + (float(costs["active"][best]) if "active" in costs else 0.0)
        open_rows = (~rolled & (optimistic < float(total[best]))).nonzero().flatten()
        return torch.sort(open_rows[torch.argsort(optimistic[open_rows])][: self.config.finalists]).values

    # ---- pieces ----------------------------------------------------------------------------
    def _unicycle(self, obs: PlannerObservation, paths: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """`unicycle_paths` of paths (K, T+1, 2) from the robot's heading, forward speed and yaw rate."""
        heading = np.array([math.cos(obs.robot_yaw), math.sin(obs.robot_yaw)])
        speed = float(np.dot(np.asarray(obs.robot_velocity, dtype=float), heading))
        return unicycle_paths(paths.double(), obs.robot_yaw, speed, obs.robot_yaw_rate_rps, DT_S, self.limits)

    def _check(self, obs: PlannerObservation) -> np.ndarray:
        ids = np.asarray(obs.ids)
        n = len(ids)
        if ids.ndim != 1 or (n and not np.issubdtype(ids.dtype, np.integer)) or len(np.unique(ids)) != n:
            raise PlannerError(f"ids must be unique integers (N,), got {ids.dtype} {ids.shape}")
        for name, shape in (("robot_position", (2,)), ("robot_velocity", (2,)), ("positions", (n, 2)), ("velocities", (n, 2))):
            value = np.asarray(getattr(obs, name), dtype=float)
            if value.shape != shape:
                raise PlannerError(f"{name}: need shape {shape}, got {value.shape}")
            if not np.all(np.isfinite(value)):
                raise PlannerError(f"{name}: holds NaN or inf")
        log_beliefs = np.asarray(obs.log_beliefs, dtype=float)
        if log_beliefs.ndim != 2 or log_beliefs.shape[0] != n or np.isnan(log_beliefs).any():
            raise PlannerError(f"log_beliefs: need (N={n}, M) without NaN, got {log_beliefs.shape}")
        if not math.isfinite(obs.robot_yaw_rate_rps):
            raise PlannerError("robot_yaw_rate_rps: is NaN or inf")
        if not (math.isfinite(obs.stamp_s) and math.isfinite(obs.robot_yaw)) or obs.stamp_s <= self._stamp:
            raise PlannerError(f"stamp {obs.stamp_s} must be finite and after the previous plan at {self._stamp}")
        return ids.astype(np.int64)

    def _goal(self, obs: PlannerObservation, ids: np.ndarray, position: np.ndarray) -> tuple[np.ndarray, int]:
        """The carrot and the id it seeks (-1: the goal's own). The goal's carrot is taken every step,
        so the loop or path resumes from wherever seeking left the robot."""
        goal = self.carrots.carrot(position)   # type: ignore[union-attr]
        if self.config.mode != "active" or not self.seeker.config.seek:
            return goal, -1
        positions, velocities = np.asarray(obs.positions, dtype=float), np.asarray(obs.velocities, dtype=float)
        log_beliefs = np.asarray(obs.log_beliefs, dtype=float)   # (N, M), checked
        look = (self.coverage.exploration(position, self.seeker.stranger_nats(log_beliefs.shape[1]), self.config.max_speed_mps,
                                          self.seeker.config.seek_probe_time_s, self.seeker.config.seek_switch_ratio)
                if self._explores() else None)
        row = self.seeker.choose(obs.stamp_s, ids, positions, log_beliefs, position, look[1] if look else 0.0)
        if self.seeker.exploring and look is not None:
            return self._carrot_toward(position, look[0]), -1
        if row is None:
            return goal, -1
        target = self.seeker.target(positions[row], velocities[row], position)
        if not bool(self.scenario.contains(target[None], BODY_RADIUS_M)[0]):   # ahead of them is a wall
            target = self.seeker.target(positions[row], np.zeros(2), position)
        return self._carrot_toward(position, target), int(ids[row])

    def _carrot_toward(self, position: np.ndarray, target: np.ndarray) -> np.ndarray:
        """The carrot for a seeking target: along the walking way to it (round the walls), within the look-ahead."""
        return bounded(position, self.coverage.routes.waypoint(position, target), self.config.carrot_lookahead_m)

    def _explores(self) -> bool:
        return self.config.mode == "active" and self.seeker.config.seek and self.seeker.config.seek_explore

    def _w_active(self, obs: PlannerObservation, ids: np.ndarray, position: np.ndarray) -> float:
        base = self.cost_config.w_active
        if self.config.mode == "inactive":
            return 0.0
        if self.config.mode == "active":
            return base
        rows = np.flatnonzero(ids == self.comfort.config.user_track_id)
        distance = float(np.linalg.norm(np.asarray(obs.positions)[rows[0]] - position)) if len(rows) else None
        return self.comfort.update(distance, base)

    def _without_closing(self, world: CrowdWorld, command: torch.Tensor) -> torch.Tensor:
        """`command` closing in on nobody within the safe distance, nor on anyone so far that one
        step of theirs at `human_reach_mps` could complete a contact (`no_closing_within`)."""
        return no_closing_within(command, world.hist[-1, -1].double(), world.hist[-1, :-1].double(),
                                 self.cost_config.safe_distance_m, self.cost_config.contact_distance_m,
                                 self.config.human_reach_mps * DT_S)

    def _closes_in(self, world: CrowdWorld, command: np.ndarray) -> bool:
        velocity = torch.as_tensor(command, dtype=torch.float64)
        return not bool(torch.equal(self._without_closing(world, velocity), velocity))

    def _command(self, world: CrowdWorld, first_action: torch.Tensor, prediction: CrowdPrediction) -> np.ndarray:
        """NN_f on the first action, then the guards: finite, within the speed limit, no less safe than
        the plan, and no closing in on anyone already within the safe distance."""
        planned = first_action.double()
        command = self.crowd.final_action(world, planned) if self.config.final_filter else planned
        command = torch.nan_to_num(command.double(), nan=0.0, posinf=0.0, neginf=0.0)
        speed = float(command.norm())
        if speed > self.config.max_speed_mps:
            command = command * (self.config.max_speed_mps / speed)
        if world.num_humans and self.config.final_filter:
            # NN_f may not make the step less safe than the checked plan: compare clearances at t+1.
            humans = prediction.paths[0, 1].double()
            robot = world.hist[-1, -1].double()

            def clearance(v: torch.Tensor) -> float:
                return float((robot + v * DT_S - humans).norm(dim=-1).min())

            if clearance(command) < self.cost_config.safe_distance_m and clearance(command) < clearance(planned):
                command = planned
        if world.num_humans:
            command = self._without_closing(world, command)
        return command.numpy()

    def _evaded(self, world: CrowdWorld, command: np.ndarray) -> tuple[np.ndarray, bool]:
        """`evasive_command` on the commanded map-frame velocity (unchanged when nobody's course meets it),
        each person on three straight courses: their velocity and it turned by -/+ `evade_turn_rad`."""
        if not (world.num_humans and self.config.evade_within_s > 0):
            return command, False
        humans, courses = turned_courses(world.hist[-1, :-1].double(), world.velocities[:-1].double(),
                                         self.config.evade_turn_rad)
        evaded, stepped = evasive_command(torch.as_tensor(command, dtype=torch.float64), world.hist[-1, -1].double(),
                                          humans, courses,
                                          self.cost_config.contact_distance_m, self.config.evade_within_s,
                                          self.config.max_speed_mps, self.scenario)
        return evaded.numpy(), stepped


def no_closing_within(command: torch.Tensor, robot: torch.Tensor, humans: torch.Tensor, safe_m: float,
                      contact_m: float, reach_m: float, passes: int = 3) -> torch.Tensor:
    """`command` (2,) m/s closing in on no human (N, 2) within `safe_m` of the robot (2,), and on the
    others at most so fast that after one step a person covering `reach_m` toward the robot could
    still not complete a contact (centre distance `contact_m`).

    The checked plan keeps clearances against the crowd's *predicted* motion; a person who
    steps the other way (a noisy walker) can then meet a robot that keeps closing: at 1.19 m a
    person lunged at 1.68 m/s while the robot closed at 0.49 m/s, and they met the next step,
    where the robot's 0.12 m decided it. Over-fast components are removed for a few passes so
    that removing one does not leave another; the result never has a larger speed than the input.
    """
    offsets = humans - robot
    distances = offsets.norm(dim=-1)
    allowed = torch.where(distances < safe_m, 0.0, ((distances - contact_m - reach_m) / DT_S).clamp(min=0.0))
    binding = (allowed < command.norm()) & (distances > 1e-6)   # only these can be closed on too fast
    if not bool(binding.any()):
        return command
    directions, limits = offsets[binding] / distances[binding].unsqueeze(-1), allowed[binding]
    for _ in range(passes):
        excess = directions @ command - limits
        if not bool((excess > 1e-9).any()):
            break
        worst = int(torch.argmax(excess))
        command = command - excess[worst] * directions[worst]
    if bool((directions @ command - limits > 1e-9).any()):   # boxed in: stand still
        command = torch.zeros_like(command)
    return command


def turned_courses(humans: torch.Tensor, velocities: torch.Tensor, turn_rad: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Each human (N, 2) on three straight courses: their velocity (N, 2) and it turned by -/+ `turn_rad`
    (one course when it is 0). Returns positions and velocities (3N or N, 2)."""
    if turn_rad <= 0:
        return humans, velocities
    turned = [torch.as_tensor(to_world(velocities.numpy(), np.full(len(velocities), angle)), dtype=velocities.dtype)
              for angle in (-turn_rad, turn_rad)]
    return humans.repeat(3, 1), torch.cat([velocities, *turned])


def straight_clearance(velocities: torch.Tensor, robot: torch.Tensor, humans: torch.Tensor,
                       human_velocities: torch.Tensor, horizon_s: float) -> torch.Tensor:
    """(V, N) m: each human's (N, 2) closest approach to the robot (2,) within `horizon_s`, all on straight
    courses: the humans at their velocities (N, 2), the robot at each of `velocities` (V, 2)."""
    start = humans - robot                                                        # (N, 2)
    relative = human_velocities.unsqueeze(0) - velocities.unsqueeze(1)            # (V, N, 2)
    when = (-(start * relative).sum(dim=-1) / relative.square().sum(dim=-1).clamp(min=1e-12)).clamp(0.0, horizon_s)
    closest: torch.Tensor = (start + when.unsqueeze(-1) * relative).norm(dim=-1)
    return closest


def evasive_command(command: torch.Tensor, robot: torch.Tensor, humans: torch.Tensor, human_velocities: torch.Tensor,
                    contact_m: float, within_s: float, max_speed_mps: float, scenario: Scenario) -> tuple[torch.Tensor, bool]:
    """The command (2,) m/s, or a step aside when the robot's straight course on it comes nearer than
    `EVADE_MARGIN_M` beyond contact to some person's straight course within `within_s` (nearer than it
    is now, for a person already that near): of the velocities up to `max_speed_mps` (EVADE_DIRECTIONS
    headings at half and full speed, standing still, the command itself), the nearest to the command
    that keeps every course that clear for twice as long (or, for a person too fast for that, for
    `within_s`) and keeps the robot in the free space; when none does, the one that falls least short
    over `within_s`. Returns (command, whether it stepped aside).

    The checked plan predicts people with the behaviour model, which has them avoid the robot, and the
    closing guard only limits the robot's own approach: a noisy walker who turned and ran at a robot
    that was backing off slowly (2.06 then 2.47 m/s from 0.87 m, against the robot's 0.13 m/s) met it
    two steps later. Stepping off their course takes one step of a holonomic base.
    """
    needed = (humans - robot).norm(dim=-1).clamp(max=contact_m + EVADE_MARGIN_M) - 1e-9      # (N,)

    def shortfall(velocities: torch.Tensor, horizon_s: float) -> torch.Tensor:
        closest = straight_clearance(velocities, robot, humans, human_velocities, horizon_s)
        worst: torch.Tensor = (needed - closest).amax(dim=-1)                      # (V,) > 0: too near
        return worst

    if float(shortfall(command[None], within_s)[0]) <= 0.0:
        return command, False
    angles = torch.arange(EVADE_DIRECTIONS, dtype=command.dtype) * (2.0 * math.pi / EVADE_DIRECTIONS)
    ring = torch.stack([torch.cos(angles), torch.sin(angles)], dim=-1)
    options = torch.cat([command[None], torch.zeros(1, 2, dtype=command.dtype),
                         0.5 * max_speed_mps * ring, max_speed_mps * ring])
    change = (options - command).norm(dim=-1)
    looks = (2.0 * within_s, within_s)              # the longer look first; a person too fast for it, the shorter
    steps = [max(int(math.ceil(horizon_s / DT_S - 1e-9)), 1) for horizon_s in looks]
    times = torch.arange(1, steps[0] + 1, dtype=command.dtype) * DT_S
    places = (robot + times[None, :, None] * options[:, None, :]).reshape(-1, 2).numpy()
    free = torch.as_tensor(scenario.contains(places, BODY_RADIUS_M).reshape(len(options), -1))   # (V, steps)
    for horizon_s, look_steps in zip(looks, steps):
        short = shortfall(options, horizon_s)
        inside = free[:, :look_steps].all(dim=1)
        keeps = (short <= 0.0) & inside
        if bool(keeps.any()):
            chosen = int(torch.argmin(torch.where(keeps, change, torch.inf)))
            break
    else:   # nothing keeps clear: the least shortfall over the shorter look, in the free space if possible
        chosen = int(torch.argmin(torch.where(inside, short, torch.inf) if bool(inside.any()) else short))
    return options[chosen], chosen != 0


def _merge(batches: list[tuple[torch.Tensor, CrowdPrediction]]) -> CrowdPrediction:
    """One prediction, in row order, from the rollout's batches (rows, prediction)."""
    if len(batches) == 1:
        return batches[0][1]
    order = torch.argsort(torch.cat([rows for rows, _ in batches]))
    predictions = [p for _, p in batches]
    timings: dict[str, float] = {}
    for p in predictions:
        for name, value in p.timings_s.items():
            timings[name] = timings.get(name, 0.0) + value
    informations = [p.expected_information for p in predictions]
    expected_information = (torch.cat(informations)[order]  # type: ignore[arg-type]
                            if all(i is not None for i in informations) else None)
    return CrowdPrediction(torch.cat([p.paths for p in predictions])[order],
                           torch.cat([p.tentative_log_beliefs for p in predictions])[order],
                           torch.cat([p.affected for p in predictions])[order],
                           min(p.steps_done for p in predictions), timings, expected_information)
