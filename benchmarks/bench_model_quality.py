"""Quality of the shipped behaviour model on held-out ORCA data, and identifiability.

    python benchmarks/bench_model_quality.py [--seeds 3 --steps 300]

1. Velocity error (heading in degrees, speed in m/s) per category and heading source, on a
   freshly generated held-out ORCA set (seed 1, never used in training).
2. Identifiability: the Bayesian filter on held-out ORCA crowds of 30 in the room
   (aggressive / normal / shy, a third each): share of humans whose expected PEN is nearest
   to their true category after `--steps` observed steps, for the four likelihoods
   (robust, the default: heavy-tailed speed term and heading term; speed_heading: Gaussian
   speed term and heading term; gaussian: on the velocity error; the paper's cosine:
   heading only), all calibrated, and both grids (the M = 27 prior grid,
   the 3 categories); and the same for humans driven by the learned model with heading
   noise sigma = pi/6 (the paper's main setting). Every human is observed (the question
   is whether the model tells them apart, not whether the robot sees them).
3. A plot of the prediction error and belief entropy over steps.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import _common
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from crowd_tools.calibrate import calibrate  # noqa: E402
from crowd_tools.dataset import DatasetConfig, generate  # noqa: E402
from crowd_sim_node.motion import make_motion_model  # noqa: E402
from crowd_sim_node.simulation import SimConfig, Simulation  # noqa: E402
from crowd_tools import metrics  # noqa: E402
from personality_estimator import personality  # noqa: E402
from personality_estimator.estimator import SHIPPED_MODEL, EstimatorConfig, Observation, PersonalityEstimator  # noqa: E402
from personality_estimator.model import load_model  # noqa: E402

TARGET_ACCURACY = 0.9


def identify(model, metadata, likelihood: str, grid: str, seed: int, steps: int, humans: str = "orca",
             motion_model_path: str = "", heading_noise_rad: float = SimConfig.heading_noise_rad) -> dict:
    """Category accuracy and PE / BE curves of the estimator on 30 humans (learned ones driven by
    `motion_model_path`, default the shipped model, with this heading noise)."""
    config = SimConfig(scenario="room", num_humans=30, crowd="aggressive=1,normal=1,shy=1", seed=seed,
                       motion_model=humans, heading_noise_rad=heading_noise_rad)
    sim = Simulation(config, make_motion_model(config, motion_model_path))
    estimator = PersonalityEstimator(EstimatorConfig(likelihood=likelihood, grid=grid), model=model, metadata=metadata)
    truth = np.array([personality.CATEGORY_NAMES.index(h.category) for h in sim.humans])
    true_pen = np.array([h.expression.pen_expressed for h in sim.humans])
    pe, be = [], []
    for _ in range(steps + 1):
        sim.step(np.zeros(2), 0.0)
        report = estimator.update(Observation(sim.time_s, np.arange(30), sim.positions[:-1].copy(),
                                              sim.velocities[:-1].copy(), sim.robot_position.copy(),
                                              sim.velocities[-1].copy()))
        pe.append(metrics.prediction_error(report.expected_pen, true_pen).mean())
        be.append(report.entropy_nats.mean())
    return {"accuracy": metrics.category_accuracy(report.expected_pen, truth), "pe": np.array(pe), "be": np.array(be)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--heldout-episodes", type=int, default=30)
    args = parser.parse_args()
    torch.set_num_threads(1)
    model, metadata = load_model(SHIPPED_MODEL)
    start = time.perf_counter()

    heldout = generate(DatasetConfig(episodes=args.heldout_episodes, seed=1), progress=False)
    quality = calibrate(model, heldout)["heldout_quality"]
    velocity_rows = [{"subset": k, "heading_err_deg": round(v["heading_error_deg_mean"], 2),
                      "speed_err_mps": round(v["speed_error_mps_mean"], 3), "rms_mps": round(v["velocity_rms_mps"], 3),
                      "samples": v["count"]} for k, v in quality.items()]
    _common.print_table(velocity_rows)

    rows, curves = [], {}
    likelihoods = ("robust", "speed_heading", "gaussian", "cosine")
    cases = [("orca", lik, grid) for lik in likelihoods for grid in ("prior", "categories")]
    cases += [("learned", lik, "categories") for lik in likelihoods]
    for humans, likelihood, grid in cases:
        runs = [identify(model, metadata, likelihood, grid, 100 + s, args.steps, humans) for s in range(args.seeds)]
        accuracy = np.array([r["accuracy"] for r in runs])
        curve = (np.mean([r["pe"] for r in runs], 0), np.mean([r["be"] for r in runs], 0))
        if humans == "orca":
            curves[(likelihood, grid)] = curve
        rows.append({"humans": humans, "likelihood": likelihood, "grid": grid,
                     "accuracy_mean": round(float(accuracy.mean()), 3), "accuracy_min": round(float(accuracy.min()), 3),
                     "final_pe": round(float(curve[0][-1]), 4), "final_be_nats": round(float(curve[1][-1]), 3)})
    _common.print_table(rows)
    for humans in ("orca", "learned"):
        best = max((r for r in rows if r["humans"] == humans), key=lambda r: r["accuracy_mean"])
        print(f"identifiability of {humans} humans after {args.steps} steps: best {best['likelihood']}/{best['grid']} "
              f"{best['accuracy_mean']:.1%} (target >= {TARGET_ACCURACY:.0%})")

    figure, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for (likelihood, grid), (pe, be) in curves.items():
        axes[0].plot(pe, label=f"{likelihood} / {grid}")
        axes[1].plot(be, label=f"{likelihood} / {grid}")
    axes[0].set(xlabel="observed steps", ylabel="PE (mean squared PEN error)", title="prediction error")
    axes[1].set(xlabel="observed steps", ylabel="belief entropy (nats)", title="belief entropy")
    axes[0].legend(fontsize=8)
    figure.suptitle("30 ORCA humans in the room (a third each aggressive / normal / shy), mean over seeds")
    figure.tight_layout()
    plot = _common.RESULTS_DIR / "model_quality.png"
    figure.savefig(plot, dpi=90)
    print(f"plot: {plot}")
    _common.write_result("model_quality", rows, {
        "velocity_error": velocity_rows, "steps": args.steps, "seeds": args.seeds, "humans": 30,
        "model": dataclasses.asdict(model.config), "calibration": metadata.get("calibration"),
        "target_accuracy": TARGET_ACCURACY, "wall_time_s": round(time.perf_counter() - start, 1)})


if __name__ == "__main__":
    main()
