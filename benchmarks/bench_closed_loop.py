"""Paired closed loops: does the active robot learn more about the crowd than the inactive one?

    python benchmarks/bench_closed_loop.py [--steps 1000] [--seeds 5] [--humans learned,orca]
        [--scenarios room,ring] [--sizes 1,5,10,30] [--jobs 2] [--set rollout.information=plugin]
        [--set estimator.goal_hypotheses=12] [--first-seed 10 --extend closed_loop_learned]
        [--inactive-from closed_loop_learned]

Each cell (scenario, N, humans) runs the same seeds in both modes: the same crowd, the same
personalities, the same noise, so the difference active - inactive of a seed is a paired
sample. Everything runs in-process (simulator, estimator, planner on one torch thread each;
`--jobs` runs at a time), with the metrics of `crowd_tools.evaluate`: PE and BE at the
last step over every human of the crowd (a human never observed counts with the uniform
belief) and their means over every 10th step (PE_mean, BE_mean: how fast the beliefs
converge, the paper's curves), #Itr = pair-steps closer than 0.3 d_H among the robot and the humans it tracks,
collisions = robot-human contact onsets, evaded = steps on which the planner's evasive step fired,
explored / sought = steps on which the seeking layer sent the carrot to the coverage map's best
cell / to a tracked person (the active robot's; 0 for the inactive one), updates_p10 / updates_median =
the 10th percentile and the median over the crowd of each human's informative belief updates (how evenly
the robot spread its attention; never scored: 0), robot_speed_mps = the robot's mean speed.
Rows: one per run, one per cell (mean paired difference with its 95 % t-interval, reductions as in RESULTS.md), and the mean over cells.
`--extend NAME` adds this invocation's seeds (from `--first-seed`) to the runs of a results file
measured with the same steps, overrides and model, and writes the cells over all of them: a
cell's interval narrows with more pairs without rerunning the first ones (the loops are
deterministic, so a rerun of an old seed gives its old row). `--scenarios` / `--sizes` may name some
cells only; each part of the file's meta lists the cells it ran, and `seeds_by_cell` the pairs each cell holds.
The file's meta keeps each part's commit, duration and where its inactive runs came from;
`--seeds 0 --extend NAME --name NAME` rescores a file's runs.
`--inactive-from NAME` takes the inactive runs from a results file instead of running them again: the
inactive robot (w_active = 0, no seeking) never reads the coverage or seek parameters, so a file measured
with the same steps, model and other overrides holds the same runs. Each cell's first seed is rerun and
must match that file to the last digit (else the code under it changed, and the reuse is refused).
The robot-distance bands follow the humans as in the experiments (`distance_bands_for`: off for
learned-model humans, on for ORCA) unless `--set` names them.
Results do not depend on compute speed (no deadline: the planner always finishes).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import multiprocessing
import time
from typing import Any

import numpy as np
import torch
from _common import RESULTS_DIR, print_table, provenance, write_result
from active_planner.coverage import CoverageConfig
from active_planner.planner_io import CostConfig, PlannerConfig
from active_planner.rollout import RolloutConfig
from active_planner.seek import SeekConfig
from bench_planner import Loop, shipped
from personality_estimator import belief
from personality_estimator.estimator import EstimatorConfig
from crowd_tools.experiment_plan import distance_bands_for
from crowd_tools.metrics import (mean_ci, observed_interactions, onsets, paired_reduction,
                                           prediction_error, in_contact)
from tqdm import tqdm

CURVE_EVERY_STEPS = 10    # PE_mean / BE_mean: the mean over these steps, how fast the beliefs converge
CONFIGS = {"planner": PlannerConfig, "costs": CostConfig, "rollout": RolloutConfig, "coverage": CoverageConfig,
           "seek": SeekConfig, "estimator": EstimatorConfig}


def parse_overrides(pairs: list[str]) -> dict[str, dict[str, Any]]:
    """{section: {field: value}} (sections: CONFIGS) from 'section.field=value' strings."""
    overrides: dict[str, dict[str, Any]] = {name: {} for name in CONFIGS}
    for pair in pairs:
        key, _, text = pair.partition("=")
        section, _, name = key.partition(".")
        if section not in CONFIGS or name not in {f.name for f in dataclasses.fields(CONFIGS[section])}:
            raise SystemExit(f"--set {pair}: unknown parameter (sections: {', '.join(CONFIGS)})")
        kind = type(getattr(CONFIGS[section](), name))
        overrides[section][name] = (text.lower() in ("1", "true", "yes")) if kind is bool else kind(text)
    return overrides


def crowd_metrics(loop: Loop, n: int) -> tuple[float, float, float, np.ndarray]:
    """PE and BE over every human of the crowd (never scored: the uniform belief), the share scored, and
    each human's belief updates that carried information (n,) (0 for the never scored)."""
    snapshot = loop.estimator.tracks.snapshot()
    grid = loop.estimator.grid
    log_b = belief.uniform(n, len(grid)).numpy()
    rows = {int(i): k for k, i in enumerate(snapshot.ids)}
    updates = np.array([snapshot.num_updates[rows[h]] if h in rows else 0 for h in range(n)], dtype=float)
    seen = updates > 0
    log_b[seen] = snapshot.log_beliefs[[rows[h] for h in np.flatnonzero(seen)]]
    log_b_t = torch.as_tensor(log_b)
    expected = belief.expected_personality(log_b_t, grid).numpy()
    truth = np.array([h.expression.pen_expressed for h in loop.sim.humans])
    return (float(prediction_error(expected, truth).mean()), float(belief.entropy(log_b_t).mean()),
            float(seen.mean()), updates)


def band_overrides(humans: str, overrides: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """The estimator's and the rollout's overrides with robot_distance_bands as the experiments set it for
    `humans` (`distance_bands_for`); a `--set` of it wins."""
    bands = {"robot_distance_bands": distance_bands_for(humans)}
    return {section: {**bands, **overrides[section]} for section in ("estimator", "rollout")}


def build_loop(scenario: str, n: int, humans: str, seed: int, mode: str, overrides: dict[str, dict[str, Any]],
               model_path: str | None) -> Loop:
    """One in-process loop (simulator, estimator, planner) on one torch thread, as a paired run builds it."""
    torch.set_num_threads(1)
    model, metadata, _ = shipped(model_path)
    planner_config = PlannerConfig(mode=mode, seed=seed, **overrides["planner"])
    banded = band_overrides(humans, overrides)
    return Loop(scenario, n, model, metadata, planner_config, RolloutConfig(**banded["rollout"]),
                seed=seed, learned_humans=humans == "learned", costs=CostConfig(**overrides["costs"]),
                coverage=CoverageConfig(**overrides["coverage"]), seek=SeekConfig(**overrides["seek"]),
                estimator=banded["estimator"])


def run_one(job: tuple[str, int, str, int, str, int, dict[str, dict[str, Any]], str | None]) -> dict[str, Any]:
    scenario, n, humans, seed, mode, steps, overrides, model_path = job
    loop = build_loop(scenario, n, humans, seed, mode, overrides, model_path)
    interactions, evaded, explored, sought, contacts, walls, curve, speeds = 0, 0, 0, 0, [], [], [], []
    started = time.perf_counter()
    for step in range(steps):
        result, wall, _ = loop.step()
        walls.append(wall)
        evaded += int(result.evaded)
        explored += int(result.exploring)
        sought += int(result.sought_id >= 0)
        sim = loop.sim
        visible = np.zeros(n, dtype=bool)
        visible[sim.visible_humans()] = True
        interactions += observed_interactions(sim.robot_position, sim.positions[:n], visible)
        contacts.append(in_contact(sim.robot_position, sim.positions[:n]))
        speeds.append(float(np.linalg.norm(sim.velocities[-1])))
        if (step + 1) % CURVE_EVERY_STEPS == 0:
            curve.append(crowd_metrics(loop, n))
    pe, be, seen, updates = crowd_metrics(loop, n)
    return dict(scenario=scenario, N=n, humans=humans, seed=seed, mode=mode, steps=steps,
                PE=pe, BE=be, PE_mean=float(np.mean([c[0] for c in curve])), BE_mean=float(np.mean([c[1] for c in curve])),
                itr=interactions, collisions=int(onsets(np.array(contacts)).sum()), evaded=evaded,
                explored=explored, sought=sought, seen=seen, robot_speed_mps=float(np.mean(speeds)),
                updates_p10=float(np.percentile(updates, 10)), updates_median=float(np.median(updates)),
                planner_p50_ms=float(np.median(walls) * 1e3), wall_s=time.perf_counter() - started)


def interval(low: float, high: float) -> str:
    """A 95 % interval to 3 significant digits: a PE difference of -0.0002 must not read as -0.000, whose
    sign the cell counts below would lose."""
    return f"[{low:.3g}, {high:.3g}]"


def cell_rows(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per cell: mean paired difference active - inactive (95 % t-interval) and the reductions."""
    rows = []
    cells = sorted({(r["scenario"], r["N"], r["humans"]) for r in runs})
    for scenario, n, humans in cells:
        by_mode = {mode: {r["seed"]: r for r in runs if (r["scenario"], r["N"], r["humans"], r["mode"]) ==
                          (scenario, n, humans, mode)} for mode in ("active", "inactive")}
        seeds = sorted(set(by_mode["active"]) & set(by_mode["inactive"]))
        row: dict[str, Any] = dict(scenario=scenario, N=n, humans=humans, pairs=len(seeds))
        for metric in ("PE", "BE", "PE_mean", "BE_mean", "itr", "seen"):
            active = np.array([by_mode["active"][s][metric] for s in seeds], dtype=float)
            inactive = np.array([by_mode["inactive"][s][metric] for s in seeds], dtype=float)
            mean, low, high, _ = mean_ci(active - inactive)
            row[f"d{metric}"] = mean
            row[f"d{metric}_ci"] = interval(low, high)
            if metric in ("PE", "BE", "PE_mean", "BE_mean"):
                reduction, r_low, r_high, _ = paired_reduction(active, inactive)
                row[f"{metric}_reduction_pct"] = 100 * reduction
                row[f"{metric}_reduction_ci"] = f"[{100 * r_low:.1f}, {100 * r_high:.1f}]"
            if metric == "itr":
                row["itr_active"], row["itr_inactive"] = float(active.mean()), float(inactive.mean())
        row["collisions"] = sum(by_mode[m][s]["collisions"] for m in by_mode for s in seeds)
        row["evaded"] = sum(by_mode[m][s]["evaded"] for m in by_mode for s in seeds)
        for count in ("explored", "sought"):   # runs measured before these were counted lack them
            counted = [by_mode["active"][s][count] for s in seeds if count in by_mode["active"][s]]
            row[f"{count}_active"] = float(np.mean(counted)) if counted else math.nan
        for spread in ("updates_p10", "updates_median", "robot_speed_mps"):   # likewise
            for mode in by_mode:
                counted = [by_mode[mode][s][spread] for s in seeds if spread in by_mode[mode][s]]
                row[f"{spread}_{mode}"] = float(np.mean(counted)) if counted else math.nan
        row["planner_p50_ms_active"] = float(np.median([by_mode["active"][s]["planner_p50_ms"] for s in seeds]))
        rows.append(row)
    return rows


def summary_rows(cells: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The mean over cells of each cell's paired difference and reduction, t-interval over cells."""
    rows = []
    for humans in sorted({c["humans"] for c in cells}):
        mine = [c for c in cells if c["humans"] == humans]
        row: dict[str, Any] = dict(humans=humans, cells=len(mine))
        for key in ("dPE", "dBE", "PE_reduction_pct", "BE_reduction_pct", "PE_mean_reduction_pct",
                    "BE_mean_reduction_pct", "ditr", "dseen"):
            mean, low, high, _ = mean_ci(np.array([c[key] for c in mine]))
            row[key] = mean
            row[f"{key}_ci"] = interval(low, high)
        row["cells_PE_lower_excl0"] = sum(1 for c in mine if _upper(c["dPE_ci"]) < 0)
        row["cells_BE_lower_excl0"] = sum(1 for c in mine if _upper(c["dBE_ci"]) < 0)
        row["cells_PE_mean_lower_excl0"] = sum(1 for c in mine if _upper(c["dPE_mean_ci"]) < 0)
        row["cells_BE_mean_lower_excl0"] = sum(1 for c in mine if _upper(c["dBE_mean_ci"]) < 0)
        row["cells_itr_higher"] = sum(1 for c in mine if c["itr_active"] > c["itr_inactive"])
        row["collisions"] = sum(c["collisions"] for c in mine)
        row["evaded"] = sum(c["evaded"] for c in mine)
        rows.append(row)
    return rows


def _results_runs(name: str, option: str) -> tuple[dict[str, Any], dict[str, Any], list[dict[str, Any]]]:
    """Results file `name`: the record, its meta and its run rows (without their section key); `option`
    names the flag in the error when it cannot be read."""
    path = RESULTS_DIR / f"{name}.json"
    try:
        record = json.loads(path.read_text())
        runs = [{k: v for k, v in r.items() if k != "section"} for r in record["rows"] if r.get("section") == "run"]
        return record, record["meta"], runs
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as err:
        raise SystemExit(f"{option} {name}: cannot read {path}: {type(err).__name__}: {err}") from err


def earlier_runs(name: str, steps: int, overrides: dict[str, dict[str, Any]], model: str,
                 cells: list[tuple[str, int, str]], seeds: range) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """The run rows of results file `name` and its parts' provenance, for `--extend`: refused when it was
    measured with other steps, overrides or model, or already holds one of `seeds` in one of `cells`."""
    record, meta, runs = _results_runs(name, "--extend")
    try:
        held = {(r["scenario"], int(r["N"]), r["humans"], int(r["seed"])) for r in runs}
    except (KeyError, TypeError, ValueError) as err:
        raise SystemExit(f"--extend {name}: a run row without its cell or seed: {type(err).__name__}: {err}") from err
    mine = dict(steps=steps, overrides=overrides, model=model)
    if {k: meta.get(k) for k in mine} != mine:
        raise SystemExit(f"--extend {name}: measured with {({k: meta.get(k) for k in mine})}, not {mine}")
    in_cells = {seed for (*cell, seed) in held if tuple(cell) in cells}
    repeated = sorted(in_cells & set(seeds))
    if repeated:
        raise SystemExit(f"--extend {name}: its cells already hold seeds {repeated}; start at --first-seed {max(in_cells) + 1}")
    legacy = {"seeds": [0, meta.get("seeds")], **{k: record.get(k) for k in ("git_commit", "git_dirty", "date_utc")}}
    parts = [dict(part) for part in meta.get("parts") or [legacy]]
    parts[-1].setdefault("duration_s", meta.get("duration_s"))    # the meta's time is its last invocation's
    return runs, [{**part, "inactive_from": part.get("inactive_from", meta.get("inactive_from"))} for part in parts]


INACTIVE_BLIND = ("coverage", "seek")    # sections the inactive robot never reads
CHECKED_METRICS = ("PE", "BE", "PE_mean", "BE_mean", "itr", "seen", "updates_median")


def _read_by_inactive(overrides: dict[str, Any] | None) -> dict[str, Any]:
    return {section: values for section, values in (overrides or {}).items() if section not in INACTIVE_BLIND}


def reused_inactive(name: str, steps: int, overrides: dict[str, dict[str, Any]], model: str,
                    cells: list[tuple[str, int, str]], seeds: range) -> dict[tuple[str, int, str, int], dict[str, Any]]:
    """The inactive run rows of results file `name` for `cells` x `seeds`, keyed (scenario, N, humans, seed), for
    `--inactive-from`: refused when it was measured with other steps, model or overrides (but for the sections
    the inactive robot never reads) or lacks one of the runs."""
    _, meta, runs = _results_runs(name, "--inactive-from")
    try:
        held = {(r["scenario"], int(r["N"]), r["humans"], int(r["seed"])): r for r in runs if r.get("mode") == "inactive"}
    except (KeyError, TypeError, ValueError) as err:
        raise SystemExit(f"--inactive-from {name}: a run row without its cell or seed: {type(err).__name__}: {err}") from err
    mine = dict(steps=steps, model=model, overrides=_read_by_inactive(overrides))
    theirs = dict(steps=meta.get("steps"), model=meta.get("model"), overrides=_read_by_inactive(meta.get("overrides")))
    if mine != theirs:
        raise SystemExit(f"--inactive-from {name}: measured with {theirs}, not {mine}")
    wanted = [(*cell, seed) for cell in cells for seed in seeds]
    missing = [key for key in wanted if key not in held]
    if missing:
        raise SystemExit(f"--inactive-from {name}: it has no inactive run for {missing[:4]}{' …' if len(missing) > 4 else ''}")
    return {key: held[key] for key in wanted}


def _same_value(old: Any, new: Any) -> bool:
    """Equal to the last digit; a NaN (a metric with nothing to score) equals a NaN."""
    both_nan = isinstance(old, float) and isinstance(new, float) and math.isnan(old) and math.isnan(new)
    return bool(old == new) or both_nan


def check_reused(rerun: list[dict[str, Any]], reused: dict[tuple[str, int, str, int], dict[str, Any]], name: str) -> None:
    """Refuse the reuse when a rerun inactive run differs from the file's in any metric."""
    for row in rerun:
        old = reused[(row["scenario"], row["N"], row["humans"], row["seed"])]
        differing = [m for m in CHECKED_METRICS if not _same_value(old[m], row[m])]
        if differing:
            raise SystemExit(f"--inactive-from {name}: {row['scenario']} N={row['N']} {row['humans']} seed {row['seed']} "
                             f"rerun differs in {differing} (the code changed since): run without it")


def pairs_by_cell(runs: list[dict[str, Any]]) -> dict[str, int]:
    """How many seeds each cell holds in both modes (an --extend may have added seeds to some cells only)."""
    modes: dict[tuple[str, int, str, int], set[str]] = {}
    for run in runs:
        modes.setdefault((run["scenario"], int(run["N"]), run["humans"], int(run["seed"])), set()).add(run["mode"])
    counts: dict[str, int] = {}
    for (scenario, n, humans, _), held in sorted(modes.items()):
        key = f"{scenario} N={n} {humans}"
        counts[key] = counts.get(key, 0) + int(held == {"active", "inactive"})
    return counts


def _upper(interval: str) -> float:
    high = float(interval.strip("[]").split(",")[1])
    return high if math.isfinite(high) else math.inf


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--seeds", type=int, default=5, help="how many seeds, from --first-seed")
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--extend", default=None, metavar="NAME",
                        help="add these seeds to the runs of benchmarks/results/NAME.json and write the cells over all")
    parser.add_argument("--humans", default="learned", help="learned (the paper's, heading noise pi/6), orca, or both")
    parser.add_argument("--scenarios", default="room,ring")
    parser.add_argument("--sizes", default="1,5,10,30")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--model", default=None, help="behaviour-model file (default: the shipped one)")
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                        help="override a planner / costs / rollout / coverage / seek / estimator parameter in both modes")
    parser.add_argument("--name", default="closed_loop", help="results file name under benchmarks/results/")
    parser.add_argument("--inactive-from", default=None, metavar="NAME",
                        help="take the inactive runs from benchmarks/results/NAME.json (each cell's first seed rerun as a check)")
    args = parser.parse_args()
    overrides = parse_overrides(args.set)
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    cells = [(scenario, int(n), humans) for scenario, n, humans in
             itertools.product(args.scenarios.split(","), args.sizes.split(","), args.humans.split(","))]
    earlier, parts = (earlier_runs(args.extend, args.steps, overrides, args.model or "shipped", cells, seeds)
                      if args.extend else ([], []))
    reused = (reused_inactive(args.inactive_from, args.steps, overrides, args.model or "shipped", cells, seeds)
              if args.inactive_from else {})
    ran = [f"{scenario} N={n} {humans}" for scenario, n, humans in cells]   # an --extend may cover some cells only
    jobs = [(scenario, n, humans, seed, mode, args.steps, overrides, args.model)
            for scenario, n, humans in cells for seed in seeds for mode in ("active", "inactive")]
    checks = [job for job in jobs if reused and job[4] == "inactive" and job[3] == seeds.start]
    jobs = [job for job in jobs if not reused or job[4] == "active"]
    jobs.sort(key=lambda job: -job[1])     # the big crowds first, so the last minutes are not one long run
    started = time.perf_counter()
    with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
        runs = []
        if checks:     # before the long part: a changed code refuses the reuse at once
            runs = list(tqdm(pool.imap_unordered(run_one, checks), total=len(checks), desc="inactive reruns"))
            check_reused(runs, reused, args.inactive_from)
            runs += [row for (*_, seed), row in reused.items() if seed != seeds.start]
        runs += list(tqdm(pool.imap_unordered(run_one, jobs), total=len(jobs), desc="closed loops"))
    runs += earlier
    runs.sort(key=lambda r: (r["humans"], r["scenario"], r["N"], r["seed"], r["mode"]))
    cells = cell_rows(runs)
    summary = summary_rows(cells)
    print("\n== cells (active - inactive, paired)")
    print_table(cells)
    print("\n== mean over cells")
    print_table(summary)
    rows = ([{"section": "run", **r} for r in runs] + [{"section": "cell", **c} for c in cells]
            + [{"section": "summary", **s} for s in summary])
    bands = {humans: {section: values["robot_distance_bands"] for section, values in band_overrides(humans, overrides).items()}
             for humans in args.humans.split(",")}
    here = provenance()
    duration_s = time.perf_counter() - started
    parts = parts + [{"seeds": [seeds.start, seeds.stop], **{k: here[k] for k in ("git_commit", "git_dirty", "date_utc")},
                      "inactive_from": args.inactive_from,     # None: every inactive run ran here
                      "cells": ran, "duration_s": duration_s}]
    meta = dict(steps=args.steps, seeds_by_cell=pairs_by_cell(runs), overrides=overrides,
                model=args.model or "shipped", parts=parts,   # [first, stop) seeds per invocation, its code and time
                robot_distance_bands=bands,   # per humans and section: what the runs used (rollout= below is --set's only)
                jobs=args.jobs, duration_s=duration_s,        # this invocation's; the parts keep the earlier ones
                planner=PlannerConfig(**overrides["planner"]).__dict__, costs=CostConfig(**overrides["costs"]).__dict__,
                rollout=RolloutConfig(**overrides["rollout"]).__dict__,
                coverage=CoverageConfig(**overrides["coverage"]).__dict__, seek=SeekConfig(**overrides["seek"]).__dict__)
    path = write_result(args.name, rows, meta)
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
