"""The main job (`make run`): the whole loop, active and inactive back to back on one seed.

    python -m crowd_tools.main_job [--steps 400 --humans 10 --scenario ring --seed 0 --modes active,inactive]

Each mode is one orchestrated run of `config/default.yaml` (simulator with learned-model
humans, estimator, planner, recorder) with `planner_node.mode` set; both use the same seed,
so the same crowd. The bags are then evaluated from the bag alone and printed side by side:
PE, BE, interactions, collisions, planner step time.
"""

from __future__ import annotations

import argparse
import datetime
import sys
import time
from pathlib import Path
from collections.abc import Mapping
from typing import Any, Sequence

from . import evaluate, orchestrate, orchestrate_config, provenance, run_data

CONTROLLER = "planner_node"
ROWS = (  # (summary key, label, format)
    ("pe", "PE (mean squared PEN error)", "{:.4f}"),
    ("be", "BE (belief entropy, nats)", "{:.3f}"),
    ("accuracy", "category accuracy", "{:.1%}"),
    ("num_believed", "people believed about", "{:d}"),
    ("interactions", "interactions (cumulative)", "{:d}"),
    ("collisions", "robot-human collisions", "{:d}"),
    ("planner_time_p50_s", "planner step p50 (ms)", "ms"),
    ("planner_time_p95_s", "planner step p95 (ms)", "ms"),
)


def _cell(value: Any, fmt: str) -> str:
    if value is None:
        return "n/a"
    if fmt == "ms":
        return f"{value * 1e3:.1f}"
    return fmt.format(value)


def comparison_table(summaries: Mapping[str, Mapping[str, Any]]) -> str:
    """A plain-text table, one column per mode."""
    modes = list(summaries)
    width = max(len(label) for _, label, _ in ROWS) + 2
    lines = ["".ljust(width) + "".join(m.rjust(12) for m in modes)]
    for key, label, fmt in ROWS:
        lines.append(label.ljust(width) + "".join(_cell(summaries[m].get(key), fmt).rjust(12) for m in modes))
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m crowd_tools.main_job", description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, default=None, help="run config (default: config/default.yaml)")
    parser.add_argument("--steps", type=int)
    parser.add_argument("--humans", type=int)
    parser.add_argument("--scenario")
    parser.add_argument("--seed", type=int)
    parser.add_argument("--modes", default="active,inactive", help="planner modes to run, comma-separated")
    parser.add_argument("--out-dir", type=Path, default=Path("bags"))
    parser.add_argument("--set", dest="sets", action="append", default=[], metavar="NODE.PARAM=VALUE")
    args = parser.parse_args(argv)
    config_path = orchestrate.resolve_config_path(args.config)
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    summaries: dict[str, Mapping[str, Any]] = {}
    start = time.perf_counter()
    try:
        base = orchestrate_config.load_config(config_path)
        for mode in [m.strip() for m in args.modes.split(",") if m.strip()]:
            raw = orchestrate_config.apply_overrides(base, {
                "steps": args.steps, "seed": args.seed, "scenario": args.scenario, "humans": args.humans,
                "name": f"{{scenario}}-n{{humans}}-seed{{seed}}-{stamp}-{mode}"}, [*args.sets, f"{CONTROLLER}.mode={mode}"])
            config = orchestrate_config.parse_config(raw)
            print(f"== {mode}")
            info = {"config_file": str(config_path), "config": raw, "git_commit": provenance.code_commit(),
                    "command": ["main_job", *(argv or sys.argv[1:])]}
            run_dir = args.out_dir / orchestrate_config.run_name(config, datetime.datetime.now(datetime.timezone.utc))
            code = orchestrate.run(config, args.out_dir, info)
            if code != 0:
                print(f"main_job: the {mode} run failed (exit {code})", file=sys.stderr)
                return code
            summaries[mode] = evaluate.evaluate_bag(run_dir / "bag").summary
    except (orchestrate_config.OrchestrationError, run_data.EvaluationError) as err:
        print(f"main_job: {err}", file=sys.stderr)
        return orchestrate.EXIT_CONFIG
    print(f"\n== active vs inactive, same seed and crowd ({time.perf_counter() - start:.0f} s wall)")
    print(comparison_table(summaries))
    return 0


if __name__ == "__main__":
    sys.exit(main())
