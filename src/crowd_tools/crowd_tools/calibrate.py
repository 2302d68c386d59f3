"""Calibrate the likelihood scales of a trained model on held-out data, and measure its errors.

    python -m crowd_tools.calibrate --model models/behaviour.pt --data data/orca_heldout.npz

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
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from personality_estimator import personality
from personality_estimator.errors import EstimatorError
from personality_estimator.estimator import EstimatorConfig, PersonalityEstimator
from personality_estimator.observation import Observation
from personality_estimator.features import MIN_FACING_SPEED_MPS
from personality_estimator.likelihood import cauchy_scale
from personality_estimator.model import BehaviourModel, load_model, save_model
from personality_estimator.train import HEADING_SOURCE_NAMES, TrainingSet

from crowd_sim_node.simulation import SimConfig, Simulation

CORRELATION_MAX_LAG_STEPS = 60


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


def error_correlation_steps(model: BehaviourModel, steps: int = 400, humans: int = 30, seed: int = 11) -> float:
    """Median integrated autocorrelation time (steps) of the model's velocity errors along tracks.

    Held-out ORCA crowd (random personalities, room); the error of each person is taken
    against the prediction at its own true personality, as the estimator computes it.
    """
    sim = Simulation(SimConfig(scenario="room", num_humans=humans, seed=seed))
    truth = np.array([h.expression.pen_expressed for h in sim.humans])
    # The "grid" is every person's true PEN: row i of person i's predictions is its own.
    estimator = PersonalityEstimator(EstimatorConfig(likelihood="gaussian", sigma_mps=1.0), model=model, metadata={},
                                     grid=truth)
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
    series = series - series.mean(axis=0)
    taus = []
    for person in range(humans):
        for axis in range(2):
            x = series[:, person, axis]
            variance = float(np.mean(x * x))
            if variance < 1e-12:
                continue
            lags = [float(np.mean(x[:-lag] * x[lag:])) / variance for lag in range(1, CORRELATION_MAX_LAG_STEPS)]
            taus.append(1.0 + 2.0 * sum(lags))
    return float(np.clip(np.median(taus), 1.0, None)) if taus else 1.0


def calibrate(model: BehaviourModel, data: TrainingSet) -> dict[str, Any]:
    """{"calibration": {...}, "heldout_quality": {...}} for `model` on `data`."""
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
    tau = error_correlation_steps(model)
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


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m crowd_tools.calibrate", description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, required=True, help="weights file (.pt), updated in place")
    parser.add_argument("--data", type=Path, required=True, help="held-out training set (.npz)")
    args = parser.parse_args(argv)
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


if __name__ == "__main__":
    sys.exit(main())
