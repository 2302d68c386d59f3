"""Calibrate the likelihood scales of a trained model on held-out data, and measure its errors.

    python -m crowd_tools.calibrate --model models/behaviour.pt --data data/orca_heldout.npz
    python -m crowd_tools.calibrate --bag BAG --out source.yaml [--model M] [--topic /people/tracks]

Per step, the Gaussian likelihood's scale is the per-axis RMS of the velocity error and the
cosine likelihood's sharpness the maximum-likelihood rate of an exponential law on the
cosine loss (1 / its mean). But a person's errors persist for many steps (the model misreads
a situation, not a single instant), so consecutive steps are not independent evidence:
counted as such, beliefs lock onto the wrong personality within seconds. The calibration
therefore also measures the errors' integrated autocorrelation time tau (in steps) along
held-out ORCA tracks (the robot's-eye estimator, a crowd of 30 in the room), and tempers
both scales by it: sigma = rms * sqrt(tau), alpha = rate / tau (and the speed term's sigma from the speed error). The robust likelihood's
speed term is a Cauchy law with the maximum-likelihood scale of the per-step speed errors,
tempered by weighting its log-density 1 / tau (the estimator reads tau from here). Everything goes into the
model file's metadata ("calibration"), where the estimator finds it when its sigma_mps /
alpha parameters are 0, with the velocity errors per category and heading source
("heldout_quality").

`--distance-bands` adds how much wider the model's errors are near the robot: a held-out ORCA
crowd (room and ring, their own seeds) with the training set's probing robot, which meets people
head-on, crosses in front of them and stands in their path; per band of a person's distance to
the robot, the Cauchy speed scale and the heading sharpness of the errors at the person's own
personality, as ratios to the band beyond the last edge (ratios below 1 are kept at 1: a band
is never made sharper than the calibration). They go into the calibration as
"robot_distance_bands", which the estimator and the planner's information term apply.

`--bag` calibrates for one data source instead (a tracker, a recorded scene): it runs the
estimator over the bag's `tracked_agents` (no robot) and takes each scored person's errors
at the grid personality that explains their track best in hindsight, since a real person's
personality is unknown. The errors left there are what the model cannot explain on this
source; their robust speed scale, heading sharpness and correlation time go into a ROS
parameters file (section `estimator_node`: `sigma_mps`, `alpha`, `error_correlation_steps`)
for the estimator node or `replay --params-file`. The model file is not changed.
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
import yaml
from crowd_bags import bag
from crowd_wiring import topics

from personality_estimator import personality
from personality_estimator.errors import EstimatorError
from personality_estimator.estimator import EstimatorConfig, PersonalityEstimator
from personality_estimator.observation import Observation
from personality_estimator.features import MIN_FACING_SPEED_MPS
from personality_estimator.likelihood import RobotDistanceBands, cauchy_scale
from personality_estimator.model import BehaviourModel, load_model, save_model
from personality_estimator.training_set import HEADING_SOURCE_NAMES, TrainingSet

from crowd_sim_node.simulation import SimConfig, Simulation

CORRELATION_MAX_LAG_STEPS = 60
DISTANCE_BAND_EDGES_M = (1.5, 3.0, 6.0)
# Held-out crowds for the distance bands: their own seeds, unlike every benchmark's (from 0).
DISTANCE_BAND_SEEDS = (1000, 1001, 1002, 1003)
SOURCE_MIN_STEPS = 8   # a person scored on fewer steps says little about the errors' correlation


@torch.no_grad()
def predict(model: BehaviourModel, data: TrainingSet, batch_size: int = 8192) -> np.ndarray:
    """Final velocities (S, 2), ego frame, at each sample's true personality."""
    out = []
    for start in range(0, len(data), batch_size):
        part = slice(start, start + batch_size)
        encoding = model.encode(*(torch.from_numpy(getattr(data, name)[part])
                                  for name in ("state", "rays", "neighbours", "neighbour_mask")))
        mu_hat = model.intermediate(encoding.latent, torch.from_numpy(data.phi[part]))
        out.append(model.final(encoding.ray_code, mu_hat).numpy())
    return np.concatenate(out).astype(float)


def velocity_errors(predicted: np.ndarray, target: np.ndarray) -> dict[str, float]:
    """Heading error (degrees, moving targets only), speed error and RMS error (m/s)."""
    moving = np.linalg.norm(target, axis=1) >= MIN_FACING_SPEED_MPS
    angle = np.arctan2(predicted[:, 1], predicted[:, 0]) - np.arctan2(target[:, 1], target[:, 0])
    heading = np.abs(np.degrees(np.arctan2(np.sin(angle), np.cos(angle))))[moving]
    speed = np.abs(np.linalg.norm(predicted, axis=1) - np.linalg.norm(target, axis=1))
    return {
        "heading_error_deg_mean": float(heading.mean()) if len(heading) else float("nan"),
        "heading_error_deg_median": float(np.median(heading)) if len(heading) else float("nan"),
        "speed_error_mps_mean": float(speed.mean()),
        "velocity_rms_mps": float(np.sqrt(np.mean(np.sum((predicted - target) ** 2, axis=1)))),
        "count": int(len(target)),
    }


def own_personality_estimator(model: BehaviourModel, sim: Simulation) -> PersonalityEstimator:
    """An estimator whose grid is `sim`'s people's true PEN: row p of person p's predictions is
    the prediction at their own personality (uncalibrated scales: only its predictions are used)."""
    truth = np.array([h.expression.pen_expressed for h in sim.humans])
    config = EstimatorConfig(scenario=sim.config.scenario, forget_after_s=0.0, likelihood="gaussian", sigma_mps=1.0)
    return PersonalityEstimator(config, model=model, metadata={}, grid=truth)


def error_correlation_steps(model: BehaviourModel, steps: int = 400, humans: int = 30, seed: int = 11,
                            personality_space: str = "paper", stop_rate_per_min: float = 0.0,
                            inertia_s: float = 0.0) -> float:
    """Median integrated autocorrelation time (steps) of the model's velocity errors along tracks.

    Held-out ORCA crowd (random personalities in `personality_space`, room, people who stop at
    `stop_rate_per_min`, velocities relaxed over `inertia_s`: the held-out set's crowd); the error of each person is taken against
    the prediction at its own true personality, as the estimator computes it.
    """
    sim = Simulation(SimConfig(scenario="room", num_humans=humans, seed=seed, personality_space=personality_space,
                               stop_rate_per_min=stop_rate_per_min, inertia_s=inertia_s))
    estimator = own_personality_estimator(model, sim)
    errors = []
    for _ in range(steps):
        sim.step(np.zeros(2), 0.0)
        obs = Observation(sim.time_s, np.arange(humans), sim.positions[:-1].copy(), sim.velocities[:-1].copy(),
                          sim.robot_position.copy(), sim.velocities[-1].copy())
        predictions = estimator.predictions()
        if len(predictions) == humans:
            predicted = np.stack([predictions[i][i] for i in range(humans)])
            errors.append(obs.velocities - predicted)
        estimator.update(obs)
    series = np.array(errors)                                      # (T, N, 2)
    return integrated_autocorrelation([series[:, person] for person in range(humans)])


def integrated_autocorrelation(tracks: Sequence[np.ndarray]) -> float:
    """Median integrated autocorrelation time (steps, >= 1) of long per-track error series (T_i, 2), per
    axis, over lags up to CORRELATION_MAX_LAG_STEPS."""
    taus = []
    for errors in tracks:
        errors = np.asarray(errors, dtype=float)
        errors = errors - errors.mean(axis=0)
        for axis in range(errors.shape[1]):
            x = errors[:, axis]
            variance = float(np.mean(x * x))
            if variance < 1e-12:
                continue
            lags = [float(np.mean(x[:-lag] * x[lag:])) / variance for lag in range(1, CORRELATION_MAX_LAG_STEPS)]
            taus.append(1.0 + 2.0 * sum(lags))
    return float(np.clip(np.median(taus), 1.0, None)) if taus else 1.0


def own_errors_by_distance(model: BehaviourModel, sim: Simulation, command: Any, steps: int,
                           on_step: Any = None, to: str = "robot") -> np.ndarray:
    """(S, 4): distance to the robot (`to` "robot") or to the nearest wall ("wall") when predicted (m),
    speed error (predicted - observed, m/s), cosine loss and observed speed (m/s) of every tracked
    person's next velocity at their own personality, over `steps` steps of `sim` with the robot
    driven by `command()` (map-frame velocity); `on_step(observation)` is called on each step before
    the robot moves (e.g. a planner beside it, which then drives the robot itself: `command` returns None)."""
    if to not in ("robot", "wall"):
        raise EstimatorError(f"own_errors_by_distance: to must be robot or wall, got {to!r}")
    own = own_personality_estimator(model, sim)
    samples: list[tuple[float, float, float, float]] = []
    distance_then: dict[int, float] = {}
    for _ in range(steps):
        ids = sim.visible_humans()
        obs = Observation(sim.time_s, ids, sim.positions[ids].copy(), sim.velocities[ids].copy(),
                          sim.robot_position.copy(), sim.velocities[-1].copy())
        predicted = own.predictions()
        for k, person in enumerate(ids.tolist()):
            if person in predicted and person in distance_then:
                seen, guess = obs.velocities[k], predicted[person][person]
                speed, guess_speed = float(np.linalg.norm(seen)), float(np.linalg.norm(guess))
                cosine = float(np.dot(seen, guess)) / max(speed * guess_speed, 1e-9)
                samples.append((distance_then[person], guess_speed - speed, 1.0 - cosine, speed))
        distance = (sim.walls.distance_to(sim.positions[ids]) if to == "wall"
                    else np.linalg.norm(sim.positions[ids] - sim.robot_position, axis=1))
        distance_then = dict(zip(ids.tolist(), distance.tolist()))
        own.update(obs)
        if on_step is not None:
            on_step(obs)
        velocity = command()
        if velocity is not None:
            sim.step(velocity, 0.0)
    return np.array(samples, dtype=float).reshape(-1, 4)


def band_statistics(samples: np.ndarray, edges_m: Sequence[float] = DISTANCE_BAND_EDGES_M,
                    label: str = "robot_m") -> list[dict[str, Any]]:
    """Per band of `own_errors_by_distance`'s samples (its `label` column names the band): count, Cauchy
    speed scale (m/s), heading sharpness (1 / mean cosine loss of people faster than MIN_FACING_SPEED_MPS),
    and both as ratios to the last band (speed_scale_ratio > 1 and alpha_ratio > 1: wider errors than
    beyond the last edge)."""
    bounds = [0.0, *edges_m, np.inf]
    rows: list[dict[str, Any]] = []
    for low, high in zip(bounds[:-1], bounds[1:]):
        inside = (samples[:, 0] >= low) & (samples[:, 0] < high)
        moving = inside & (samples[:, 3] >= MIN_FACING_SPEED_MPS)
        rows.append({label: f"{low:g}-{high:g}", "samples": int(inside.sum()),
                     "speed_scale_mps": cauchy_scale(samples[inside, 1]) if inside.sum() > 2 else float("nan"),
                     "heading_alpha": 1.0 / max(float(samples[moving, 2].mean()), 1e-9) if moving.any() else float("nan")})
    far = rows[-1]
    for row in rows:
        row["speed_scale_ratio"] = row["speed_scale_mps"] / far["speed_scale_mps"]
        row["alpha_ratio"] = far["heading_alpha"] / row["heading_alpha"]
    return rows


def robot_distance_bands(model: BehaviourModel, steps: int = 600, humans: int = 10,
                         seeds: Sequence[int] = DISTANCE_BAND_SEEDS) -> tuple[RobotDistanceBands, list[dict[str, Any]]]:
    """The bands (see the module docstring) and their statistics, from held-out ORCA crowds in the
    room and the ring with the probing robot."""
    from .dataset import ProbingRobot    # the training set's robot; dataset imports nothing from here

    parts = []
    for scenario in ("room", "ring"):
        for seed in seeds:
            sim = Simulation(SimConfig(scenario=scenario, num_humans=humans, seed=seed))
            parts.append(own_errors_by_distance(model, sim, ProbingRobot(sim, np.random.default_rng(seed)).command, steps))
    rows = band_statistics(np.concatenate(parts))
    if any(row["samples"] < 30 for row in rows):
        raise EstimatorError(f"distance bands: too few samples per band ({[row['samples'] for row in rows]})")
    bands = RobotDistanceBands(DISTANCE_BAND_EDGES_M, tuple(max(1.0, row["speed_scale_ratio"]) for row in rows),
                               tuple(max(1.0, row["alpha_ratio"]) for row in rows))
    return bands, rows


def calibrate(model: BehaviourModel, data: TrainingSet) -> dict[str, Any]:
    """{"calibration": {...}, "heldout_quality": {...}} for `model` on `data`."""
    if data.own_speed != model.config.own_speed:
        raise EstimatorError(f"the held-out set's inputs have own_speed={data.own_speed}, "
                             f"the model's {model.config.own_speed}")
    predicted = predict(model, data)
    target = data.target_velocity_ego.astype(float)
    error = predicted - target
    moving = np.linalg.norm(target, axis=1) >= MIN_FACING_SPEED_MPS
    cosine = np.sum(predicted * target, axis=1) / np.maximum(
        np.linalg.norm(predicted, axis=1) * np.linalg.norm(target, axis=1), 1e-12)
    rms = float(np.sqrt(np.mean(error**2)))
    speed_error = np.linalg.norm(predicted, axis=1) - np.linalg.norm(target, axis=1)
    speed_rms = float(np.sqrt(np.mean(speed_error**2)))
    rate = float(1.0 / max(np.mean(1.0 - cosine[moving]), 1e-6))
    crowd = data.metadata.get("config", {})        # the held-out set's crowd
    tau = error_correlation_steps(model, personality_space=str(crowd.get("personality_space", personality.PAPER_SPACE.name)),
                                  stop_rate_per_min=float(crowd.get("stop_rate_per_min", 0.0)),
                                  inertia_s=float(crowd.get("inertia_s", 0.0)))
    calibration = {
        "sigma_mps": rms * float(np.sqrt(tau)), "sigma_speed_mps": speed_rms * float(np.sqrt(tau)), "alpha": rate / tau,
        "robust_speed_scale_mps": cauchy_scale(speed_error),
        "per_step_rms_mps": rms, "per_step_alpha": rate, "error_correlation_steps": tau,
        "samples": int(len(data)),
    }
    category = personality.classify(data.phi.astype(float))
    quality: dict[str, Any] = {"all": velocity_errors(predicted, target)}
    for c, name in enumerate(personality.CATEGORY_NAMES):
        for code, source in HEADING_SOURCE_NAMES.items():
            rows = (category == c) & (data.heading_source == code)
            if rows.any():
                quality[f"{name}/{source}"] = velocity_errors(predicted[rows], target[rows])
    return {"calibration": calibration, "heldout_quality": quality}


def pooled_autocorrelation_time(tracks: Sequence[np.ndarray]) -> float:
    """Integrated autocorrelation time (steps, >= 1) of many short error series (T_i, 2) pooled: the
    lag-k correlation summed over every track and axis, added up to the first lag where it is <= 0.
    Per-track estimates on a real scene's tracks (often under 30 steps) are biased toward 1."""
    centred = [np.asarray(e, dtype=float) - np.asarray(e, dtype=float).mean(axis=0) for e in tracks]
    variance = sum(float(np.sum(e * e)) for e in centred)
    if variance < 1e-12:
        return 1.0
    tau = 1.0
    for lag in range(1, CORRELATION_MAX_LAG_STEPS):
        rho = sum(float(np.sum(e[:-lag] * e[lag:])) for e in centred if len(e) > lag) / variance
        if rho <= 0:
            break
        tau += 2.0 * rho
    return tau


def scored_tracks(bag_path: Path, estimator: PersonalityEstimator,
                  tracks_topic: str = topics.TRACKS) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Per person: (T, M, 2) predictions per personality and (T, 2) observed velocities on the steps
    the estimator scored them, from the bag's tracks (malformed messages skipped, as the node does)."""
    from personality_estimator import conversions   # decodes rosbags' messages: needs the workspace

    predicted: dict[int, list[np.ndarray]] = defaultdict(list)
    observed: dict[int, list[np.ndarray]] = defaultdict(list)
    for _, _, msg in bag.read_messages(bag_path, [tracks_topic]):
        try:
            ticks = estimator.ticks(conversions.observation_from_msgs(msg, None))
        except EstimatorError:
            continue
        for tick in ticks:
            before = estimator.predictions()
            report = estimator.update(tick)
            for row in np.flatnonzero(report.scored):
                person = int(report.ids[row])
                predicted[person].append(before[person])
                observed[person].append(np.asarray(tick.velocities, dtype=float)[row])
    return {person: (np.array(predicted[person]), np.array(observed[person])) for person in predicted}


def calibrate_source(tracks: dict[int, tuple[np.ndarray, np.ndarray]], min_steps: int = SOURCE_MIN_STEPS) -> dict[str, Any]:
    """The estimator parameters for one source from `scored_tracks`: each person's errors at the grid
    personality with the least squared velocity error over their track (people scored < min_steps skipped)."""
    speed_errors, cosines, series = [], [], []
    for predictions, velocities in tracks.values():
        if len(velocities) < min_steps:
            continue
        best = int(np.argmin(np.sum((predictions - velocities[:, None]) ** 2, axis=(0, 2))))
        error = predictions[:, best] - velocities
        series.append(error)
        speed_errors.append(np.linalg.norm(predictions[:, best], axis=1) - np.linalg.norm(velocities, axis=1))
        moving = np.linalg.norm(velocities, axis=1) >= MIN_FACING_SPEED_MPS
        norms = np.linalg.norm(predictions[moving, best], axis=1) * np.linalg.norm(velocities[moving], axis=1)
        cosines.append(np.sum(predictions[moving, best] * velocities[moving], axis=1) / np.maximum(norms, 1e-12))
    if not series:
        raise EstimatorError(f"no person was scored on {min_steps} steps or more: nothing to calibrate on")
    speed, cosine = np.concatenate(speed_errors), np.concatenate(cosines)
    tau = pooled_autocorrelation_time(series)
    rate = 1.0 / max(float(np.mean(1.0 - cosine)), 1e-6) if len(cosine) else 0.0
    return {"sigma_mps": cauchy_scale(speed), "alpha": rate / tau, "error_correlation_steps": tau,
            "people": len(series), "samples": int(len(speed)),
            "speed_error_rms_mps": float(np.sqrt(np.mean(speed ** 2)))}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m crowd_tools.calibrate", description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, help="weights file (.pt): updated in place with --data; "
                        "with --bag the one to calibrate for, a file or a shipped model's name ('walkers'; "
                        "default: the simulation model), written into the parameters file beside its scales")
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--data", type=Path, help="held-out training set (.npz)")
    source.add_argument("--bag", type=Path, help="a bag of tracked agents from one source (tracker, scene)")
    source.add_argument("--distance-bands", action="store_true",
                        help="add the robot-distance bands to the model file's calibration (held-out ORCA crowds)")
    parser.add_argument("--out", type=Path, help="with --bag: the ROS parameters file to write")
    parser.add_argument("--topic", default=topics.TRACKS, help="with --bag: the tracks topic in the bag")
    args = parser.parse_args(argv)
    if args.bag is not None:
        if args.out is None:
            parser.error("--bag needs --out (the parameters file to write)")
        return _calibrate_bag(args.bag, args.out, args.model, args.topic)
    if args.model is None:
        parser.error("--data and --distance-bands need --model (the weights file to calibrate)")
    if args.distance_bands:
        return _calibrate_bands(args.model)
    try:
        model, metadata = load_model(args.model)
        result = calibrate(model, TrainingSet.load(args.data))
    except EstimatorError as err:
        print(f"calibrate: {err}", file=sys.stderr)
        return 2
    metadata.update(result, heldout_data=args.data.name)
    save_model(args.model, model, model.config, metadata)
    c = result["calibration"]
    print(f"calibrated {args.model}: sigma_mps={c['sigma_mps']:.4f} alpha={c['alpha']:.3f} "
          f"robust_speed_scale_mps={c['robust_speed_scale_mps']:.4f} (per-step rms "
          f"{c['per_step_rms_mps']:.4f} m/s, errors correlated over {c['error_correlation_steps']:.1f} steps) "
          f"on {c['samples']} samples")
    for key, q in result["heldout_quality"].items():
        print(f"  {key:22s} heading {q['heading_error_deg_mean']:6.2f} deg  speed {q['speed_error_mps_mean']:.3f} m/s"
              f"  rms {q['velocity_rms_mps']:.3f} m/s  n={q['count']}")
    return 0


def _calibrate_bands(model_path: Path) -> int:
    try:
        model, metadata = load_model(model_path)
        if "calibration" not in metadata:
            raise EstimatorError(f"{model_path} has no calibration yet: calibrate it with --data first")
        bands, rows = robot_distance_bands(model)
    except EstimatorError as err:
        print(f"calibrate: {err}", file=sys.stderr)
        return 2
    metadata["calibration"]["robot_distance_bands"] = bands.to_dict()
    metadata["robot_distance_band_statistics"] = rows
    save_model(model_path, model, model.config, metadata)
    print(f"calibrated {model_path}: robot-distance bands below {', '.join(f'{e:g}' for e in bands.edges_m)} m and beyond")
    for row, speed, alpha in zip(rows, bands.speed_scale_ratio, bands.alpha_ratio):
        print(f"  {row['robot_m']:>8s} m  n={row['samples']:5d}  speed scale {row['speed_scale_mps']:.3f} m/s (x{speed:.2f})"
              f"  heading alpha {row['heading_alpha']:5.1f} (/{alpha:.2f})")
    return 0


def _calibrate_bag(bag_path: Path, out: Path, model_path: Path | None, tracks_topic: str) -> int:
    from personality_estimator.replay import resolve_topic   # the bag's name for the topic, with or without "/"

    try:
        config = EstimatorConfig(scenario="open", model_path=str(model_path or ""), forget_after_s=0.0)
        estimator = PersonalityEstimator(config)
        topic = resolve_topic(list(bag.message_counts(bag_path)), tracks_topic)
        if topic is None:
            raise EstimatorError(f"{bag_path} has no {tracks_topic!r} topic; name it with --topic")
        result = calibrate_source(scored_tracks(bag_path, estimator, topic))
    except (EstimatorError, bag.BagError) as err:
        print(f"calibrate: {err}", file=sys.stderr)
        return 2
    parameters: dict[str, Any] = {name: result[name] for name in ("sigma_mps", "alpha", "error_correlation_steps")}
    if model_path is not None:      # the scales belong to this model
        parameters["model_path"] = str(model_path)
    out.write_text(yaml.safe_dump({"estimator_node": {"ros__parameters": parameters}}, sort_keys=False))
    model_scale = estimator.scales.get("robust_speed_scale_mps", float("nan"))
    print(f"calibrated for {bag_path} on {result['people']} people, {result['samples']} steps: "
          f"sigma_mps={result['sigma_mps']:.4f} (the model file's {model_scale:.4f}) alpha={result['alpha']:.3f} "
          f"error_correlation_steps={result['error_correlation_steps']:.1f}; wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
