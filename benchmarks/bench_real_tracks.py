"""The shipped models and the estimator on the two recorded ETH scenes (real people, not simulated).

    source tools/env.sh && python benchmarks/bench_real_tracks.py [--scenes eth,hotel] [--models sim,walkers]
        [--goal-hypotheses 0,12]

Two models: "sim", the simulation default (the paper's personality space), and "walkers", trained
on crowds in the walkers' space with people who stop (estimator model_path 'walkers'). Every
figure below is given for each (column `model`); each model's PENs are read in its own space.

Each scene's obsmat file (/work/shared/data/pedestrians/, positions only: the file's own
velocities are not used) is imported with import_tracks at its native 0.4 s step (causal
velocities, each track published from its 2nd sample) into a bag, read back and fed to the
estimator message by message as replay does, with no walls (scenario open) and no robot.
`observe` is `update` on each tick the resampler completes; the benchmark makes those two
calls itself so that it sees each model step's observation.

1. One-step-ahead prediction. At every model step (0.25 s) the velocity the estimator
   observes is compared with the prediction made one step before (the person seen on both
   steps and on the two before, so that every method has its inputs), by
     model_belief  the model's M per-personality predictions (estimator.predictions())
                   weighted by the person's belief of that step (the mixture's mean)
     model_fixed   the model at one personality for everybody: the grid point nearest the
                   prior's mean (the same network pass)
     cv            constant velocity: the last observed velocity
     cv3           the mean of the last 3 observed velocities
   RMS speed error (m/s), median heading error (degrees, where the observed speed is at
   least MOVING_MPS) and RMS velocity error (m/s); for everybody, and for the steps at which
   someone else was within NEAR_M.
2. Inferred personalities of the scored people, from their last belief: Spearman's rho
   between each person's mean observed speed and the preferred speed of their expected PEN
   (personality.express: the ORCA parameters the PEN maps to), and the category shares
   (the category nearest the expected PEN, as the accuracy metric counts them).
3. Nuisance: the share of the people scored in both runs whose category changes when the
   tracks are resampled to 0.25 s on import instead of 0.4 s, and when a static robot stands
   at the scene's mean position.
Every figure twice: with the likelihood scales of the model file (calibrated on simulated
ORCA crowds), and with those of `calibrate --bag` on the *other* scene (one source, the ETH
recordings, calibrated on data the scene's figures do not come from): rows `likelihood`
"model" and "source". These are measurements of the shipped model; nothing is fitted to the
scene measured. Each `--goal-hypotheses` G (column `goal_hypotheses`; 0 = the heading from
the track) repeats everything with the estimator's goal integrated out over G map-frame bins
and the track's heading.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import tempfile
import time
from pathlib import Path

import _common
import numpy as np
import torch
from crowd_bags import bag
from crowd_bags.import_tracks import ImportOptions, import_tracks
from crowd_tools import metrics
from crowd_tools.calibrate import calibrate_source, scored_tracks
from personality_estimator import personality
from personality_estimator.conversions import observation_from_msgs
from personality_estimator.estimator import SHIPPED_MODELS, EstimatorConfig, PersonalityEstimator
from personality_estimator.observation import Observation
from personality_estimator.units import DT_S
from scipy.stats import spearmanr

SCENES = {"eth": "eth_obsmat.txt", "hotel": "hotel_obsmat.txt"}
DATA_DIR = Path("/work/shared/data/pedestrians")
NATIVE_STEP_S = 0.4
RESAMPLED_STEP_S = 0.25
MOVING_MPS = 0.2          # below this the observed heading is mostly tracking noise
NEAR_M = 2.0
SMOOTHING_STEPS = 3
METHODS = ("model_belief", "model_fixed", "cv", "cv3")
PRIOR_SAMPLES = 20000
MODELS = {"sim": "", "walkers": "walkers"}     # name in the results -> estimator model_path


@dataclasses.dataclass
class Run:
    """What one pass of a scene through the estimator gave."""

    observed: list[np.ndarray]                 # per scored sample: the observed velocity (2,)
    predicted: dict[str, list[np.ndarray]]     # method -> per sample (2,)
    near: list[bool]                           # someone within NEAR_M when the prediction was made
    speeds: dict[int, list[float]]             # id -> observed speeds on its steps
    final_pen: dict[int, np.ndarray]           # scored id -> expected PEN of its last belief
    space: personality.ParameterSpace          # the model's: what its PENs mean in ORCA terms
    ticks: int = 0
    seconds: float = 0.0


def import_scene(source: Path, out: Path, step_s: float | None) -> Path:
    import_tracks(source, out, options=ImportOptions(step_s=step_s), progress=False)
    return out


def scene_centre(bag_path: Path) -> np.ndarray:
    positions = [[a.pose.pose.position.x, a.pose.pose.position.y]
                 for _, _, msg in bag.read_messages(bag_path, ["tracked_agents"]) for a in msg.agents]
    return np.mean(positions, axis=0)


def fixed_index(grid: np.ndarray, space: personality.ParameterSpace) -> int:
    """The grid point nearest the prior's mean PEN."""
    prior_mean = space.sample_prior_pen(PRIOR_SAMPLES, np.random.default_rng(0)).mean(axis=0)
    return int(metrics.nearest_grid_index(grid, prior_mean))


def source_config(bag_path: Path, base: EstimatorConfig) -> EstimatorConfig:
    """`base` with the likelihood scales `calibrate --bag` gives on `bag_path`."""
    found = calibrate_source(scored_tracks(bag_path, PersonalityEstimator(dataclasses.replace(base, forget_after_s=0.0))))
    return dataclasses.replace(base, sigma_mps=found["sigma_mps"], alpha=found["alpha"],
                               error_correlation_steps=found["error_correlation_steps"])


def run_scene(bag_path: Path, config: EstimatorConfig, robot_at: np.ndarray | None = None) -> Run:
    """Feed the bag's tracks to a fresh estimator; collect the one-step predictions and the final beliefs."""
    estimator = PersonalityEstimator(config)
    fixed = fixed_index(estimator.grid, estimator.space)
    run = Run([], {m: [] for m in METHODS}, [], {}, {}, estimator.space)
    beliefs: dict[int, np.ndarray] = {}            # id -> belief of the previous step
    history: dict[int, list[np.ndarray]] = {}      # id -> its last velocities on consecutive steps
    previous: Observation | None = None
    start = time.perf_counter()
    for _, _, msg in bag.read_messages(bag_path, ["tracked_agents"]):
        obs = observation_from_msgs(msg, None)
        if robot_at is not None:
            obs = dataclasses.replace(obs, robot_position=robot_at, robot_velocity=np.zeros(2))
        for tick in estimator.ticks(obs):
            predictions = estimator.predictions()
            consecutive = previous is not None and tick.stamp_s - previous.stamp_s <= 1.5 * DT_S
            if consecutive:
                score_step(run, tick, previous, predictions, beliefs, history, fixed)
            report = estimator.update(tick)
            run.ticks += 1
            history = {int(k): (history.get(int(k), []) if consecutive else [])[-(SMOOTHING_STEPS - 1):] + [v]
                       for k, v in zip(tick.ids, tick.velocities)}
            beliefs = {int(k): p for k, p in zip(report.ids, report.probabilities)}
            for k, v, pen, n in zip(report.ids, tick.velocities, report.expected_pen, report.num_updates):
                run.speeds.setdefault(int(k), []).append(float(np.hypot(*v)))
                if n > 0:
                    run.final_pen[int(k)] = pen
            previous = tick
    run.seconds = time.perf_counter() - start
    return run


def score_step(run: Run, tick: Observation, previous: Observation, predictions: dict[int, np.ndarray],
               beliefs: dict[int, np.ndarray], history: dict[int, list[np.ndarray]], fixed: int) -> None:
    """Compare `tick`'s velocities with what each method predicted at `previous` (one model step before)."""
    before = {int(k): row for row, k in enumerate(previous.ids)}
    for row, key in enumerate(tick.ids.tolist()):
        past = history.get(key, [])
        if key not in predictions or key not in before or len(past) < SMOOTHING_STEPS:
            continue
        others = np.delete(previous.positions, before[key], axis=0)
        distances = np.linalg.norm(others - previous.positions[before[key]], axis=1)
        run.observed.append(tick.velocities[row])
        run.near.append(bool(len(distances) and distances.min() < NEAR_M))
        run.predicted["model_belief"].append(beliefs[key] @ predictions[key])
        run.predicted["model_fixed"].append(predictions[key][fixed])
        run.predicted["cv"].append(past[-1])
        run.predicted["cv3"].append(np.mean(past[-SMOOTHING_STEPS:], axis=0))


def errors(observed: np.ndarray, predicted: np.ndarray) -> dict[str, float]:
    speed_error = np.linalg.norm(predicted, axis=1) - np.linalg.norm(observed, axis=1)
    moving = np.linalg.norm(observed, axis=1) >= MOVING_MPS
    angle = np.arctan2(predicted[:, 1], predicted[:, 0]) - np.arctan2(observed[:, 1], observed[:, 0])
    heading = np.degrees(np.abs(np.angle(np.exp(1j * angle[moving]))))
    return {"rms_speed_err_mps": round(float(np.sqrt(np.mean(speed_error**2))), 4),
            "median_heading_err_deg": round(float(np.median(heading)), 2) if len(heading) else float("nan"),
            "rms_velocity_err_mps": round(float(np.sqrt(np.mean(np.sum((predicted - observed)**2, axis=1)))), 4),
            "moving_samples": int(moving.sum())}


def categories(run: Run) -> dict[int, int]:
    return {k: int(personality.classify(pen)) for k, pen in run.final_pen.items()}


def changed_share(base: dict[int, int], other: dict[int, int]) -> tuple[float, int]:
    common = sorted(set(base) & set(other))
    return (float(np.mean([base[k] != other[k] for k in common])) if common else float("nan")), len(common)


def scene_row(base: Run, at_025: Run, with_robot: Run) -> dict[str, float | int]:
    """Section 2 and 3 figures of one scene under one likelihood."""
    cats = categories(base)
    scored = sorted(cats)
    mean_speed = [float(np.mean(base.speeds[k])) for k in scored]
    preferred = [float(base.space.express(base.final_pen[k]).parameters[4]) for k in scored]
    rho, p_value = spearmanr(mean_speed, preferred)
    shares = metrics.category_proportions(np.array([cats[k] for k in scored]))
    changed_resampling, n_resampling = changed_share(cats, categories(at_025))
    changed_robot, n_robot = changed_share(cats, categories(with_robot))
    return {"people_scored": len(scored), "model_steps": base.ticks,
            "spearman_speed_vs_pref": round(float(rho), 3), "spearman_p": float(f"{p_value:.3g}"),
            **{f"share_{name}": round(float(s), 3) for name, s in zip(personality.CATEGORY_NAMES, shares)},
            "changed_0.25s_vs_0.4s": round(changed_resampling, 3), "compared_0.25s": n_resampling,
            "changed_static_robot": round(changed_robot, 3), "compared_robot": n_robot,
            "mean_observed_speed_mps": round(float(np.mean(mean_speed)), 3),
            "estimator_s": round(base.seconds, 1)}


def _measure(scene: str, model: str, likelihood: str, config: EstimatorConfig, native: Path, resampled: Path,
             centre: np.ndarray, prediction_rows: list[dict[str, object]], scene_rows: list[dict[str, object]]) -> None:
    """One scene, model, likelihood and G: the three runs, their prediction and scene rows."""
    base, at_025 = run_scene(native, config), run_scene(resampled, config)
    with_robot = run_scene(native, config, centre)
    observed = np.array(base.observed)
    near = np.array(base.near)
    label = {"scene": scene, "model": model, "likelihood": likelihood, "goal_hypotheses": config.goal_hypotheses}
    for subset, mask in (("all", np.ones(len(near), bool)), (f"near<{NEAR_M:g}m", near)):
        for method in METHODS:
            prediction_rows.append({**label, "subset": subset, "method": method, "samples": int(mask.sum()),
                                    **errors(observed[mask], np.array(base.predicted[method])[mask])})
    scene_rows.append({**label, **scene_row(base, at_025, with_robot)})
    print(f"{scene} ({model} model, {likelihood} likelihood, G = {config.goal_hypotheses}): "
          f"{scene_rows[-1]['people_scored']} people scored, "
          f"{base.ticks} model steps, runs {base.seconds:.0f} / {at_025.seconds:.0f} / "
          f"{with_robot.seconds:.0f} s", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", default=",".join(SCENES), help=f"comma-separated, of {', '.join(SCENES)}")
    parser.add_argument("--models", default=",".join(MODELS), help=f"comma-separated, of {', '.join(MODELS)}")
    parser.add_argument("--goal-hypotheses", default="0", help="comma-separated G values (0: the heading from the track)")
    args = parser.parse_args()
    goal_counts = [int(g) for g in args.goal_hypotheses.split(",")]
    models = args.models.split(",")
    torch.set_num_threads(1)
    start = time.perf_counter()
    prediction_rows, scene_rows = [], []
    calibrations = {}
    with tempfile.TemporaryDirectory(prefix="real_tracks_") as tmp:
        natives = {scene: import_scene(DATA_DIR / file, Path(tmp) / f"{scene}_native", None)
                   for scene, file in SCENES.items()}
        for scene in args.scenes.split(","):
            native = natives[scene]
            resampled = import_scene(DATA_DIR / SCENES[scene], Path(tmp) / f"{scene}_resampled", RESAMPLED_STEP_S)
            centre = scene_centre(native)
            other = next(s for s in SCENES if s != scene)
            for model, goals in itertools.product(models, goal_counts):
                base_config = EstimatorConfig(scenario="open", model_path=MODELS[model], goal_hypotheses=goals)
                configs = {"model": base_config, "source": source_config(natives[other], base_config)}
                calibrations[f"{scene}/{model}/G{goals}"] = {"calibrated_on": other, **{
                    name: getattr(configs["source"], name) for name in ("sigma_mps", "alpha", "error_correlation_steps")}}
                for likelihood, config in configs.items():
                    _measure(scene, model, likelihood, config, native, resampled, centre, prediction_rows, scene_rows)
    _common.print_table(prediction_rows)
    print()
    _common.print_table(scene_rows)
    wall = round(time.perf_counter() - start, 1)
    print(f"wall time {wall} s")
    _common.write_result("real_tracks", prediction_rows, {
        "scenes": scene_rows, "data": {s: str(DATA_DIR / f) for s, f in SCENES.items() if s in args.scenes.split(",")},
        "import": {"step_s": NATIVE_STEP_S, "velocities": "causal (backward difference)", "confirm_steps": 2,
                   "resampled_step_s": RESAMPLED_STEP_S},
        "estimator": dataclasses.asdict(EstimatorConfig(scenario="open")),
        "models": {name: str(SHIPPED_MODELS[path]) for name, path in MODELS.items() if name in models},
        "source_calibration": calibrations,
        "model_belief": "belief-weighted mean of the M per-personality predictions (estimator.predictions())",
        "model_fixed": "the grid point nearest the prior's mean PEN",
        "cv3_steps": SMOOTHING_STEPS, "moving_mps": MOVING_MPS, "near_m": NEAR_M,
        "sample": "a person on a model step and the 3 before it, all consecutive; observed = the estimator's "
                  "interpolated tick velocity",
        "robot": "static, at the scene's mean position, zero velocity",
        "wall_time_s": wall})


if __name__ == "__main__":
    main()
