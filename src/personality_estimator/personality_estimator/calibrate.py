"""Calibrate the likelihood scales of a trained model on held-out data, and measure its errors.

    python -m personality_estimator.calibrate --model models/behaviour.pt --data data/orca_heldout.npz

The Gaussian likelihood's sigma is the per-axis RMS of the velocity error; the cosine
likelihood's alpha is the maximum-likelihood rate of an exponential law on the cosine loss
(1 / its mean). Both go into the model file's metadata ("calibration"), where the estimator
finds them when its sigma_mps / alpha parameters are 0. The velocity errors per category
and heading source go there too ("heldout_quality").
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from . import personality
from .errors import EstimatorError
from .features import MIN_FACING_SPEED_MPS
from .model import BehaviourModel, load_model, save_model
from .train import HEADING_SOURCE_NAMES, TrainingSet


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


def calibrate(model: BehaviourModel, data: TrainingSet) -> dict[str, Any]:
    """{"calibration": {...}, "heldout_quality": {...}} for `model` on `data`."""
    predicted = predict(model, data)
    target = data.target_velocity_ego.astype(float)
    error = predicted - target
    moving = np.linalg.norm(target, axis=1) >= MIN_FACING_SPEED_MPS
    cosine = np.sum(predicted * target, axis=1) / np.maximum(
        np.linalg.norm(predicted, axis=1) * np.linalg.norm(target, axis=1), 1e-12)
    calibration = {
        "sigma_mps": float(np.sqrt(np.mean(error**2))),
        "alpha": float(1.0 / max(np.mean(1.0 - cosine[moving]), 1e-6)),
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
    parser = argparse.ArgumentParser(prog="python -m personality_estimator.calibrate", description=__doc__.splitlines()[0])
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
    print(f"calibrated {args.model}: sigma_mps={c['sigma_mps']:.4f} alpha={c['alpha']:.3f} on {c['samples']} samples")
    for key, q in result["heldout_quality"].items():
        print(f"  {key:22s} heading {q['heading_error_deg_mean']:6.2f} deg  speed {q['speed_error_mps_mean']:.3f} m/s"
              f"  rms {q['velocity_rms_mps']:.3f} m/s  n={q['count']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
