"""The user study with synthetic participants at full length: 12 bots of known PEN play the
paper's 160 s part I, and `study` computes the Spearman correlations and the accuracy.

    source tools/env.sh && python benchmarks/bench_study.py [--count 12] [--part1-s 160] [--jobs 2]

Each bot (a prior draw of PEN; `crowd_study.bots`) plays alone through the game graph
(`config/game.yaml`, 10 ORCA humans, the active planner, the robot seeing the whole room) in
lock-step, so the figures do not depend on the machine. Writes benchmarks/results/study.json
(the rows: Spearman rho and one-sided p of estimated vs self-reported P, E, N and overall;
3-category and 2-class accuracy and weighted F1) and keeps the sessions and the study's
tables under --out.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import _common

sys.path.insert(0, str(_common.REPO_ROOT / "src" / "crowd_study"))

from crowd_study import bots  # noqa: E402  (after the path)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--count", type=int, default=12)
    parser.add_argument("--part1-s", type=float, default=160.0)
    parser.add_argument("--humans", type=int, default=10)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", type=Path, default=_common.REPO_ROOT / "sessions" / "bench-study")
    args = parser.parse_args()
    if args.out.exists() and any(args.out.rglob("session.yaml")):
        print(f"bench_study: {args.out} holds sessions already; remove it or pass --out", file=sys.stderr)
        return 2
    t0 = time.monotonic()
    code = bots.main(["--count", str(args.count), "--part1-s", str(args.part1_s), "--humans", str(args.humans),
                      "--jobs", str(args.jobs), "--out", str(args.out)])
    if code != 0:
        return code
    report = json.loads((args.out / "study" / "study.json").read_text())
    rows = [{"statistic": f"Spearman rho {name}", "value": r["rho"], "p (one-sided)": r["p_one_sided"], "n": r["n"]}
            for name, r in report["spearman"].items()]
    for key, label in (("categories", "3 categories"), ("two_classes", "2 classes")):
        c = report[key]
        rows.append({"statistic": f"accuracy, {label}", "value": c["accuracy"], "p (one-sided)": "", "n": c["n"]})
        rows.append({"statistic": f"weighted F1, {label}", "value": c["weighted_f1"], "p (one-sided)": "", "n": c["n"]})
    print()
    _common.print_table(rows)
    path = _common.write_result("study", rows, {
        "bots": args.count, "part1_s": args.part1_s, "humans": args.humans, "scored": report["scored"],
        "confusion_3": report["categories"]["confusion"], "mann_whitney": report["mann_whitney"],
        "sessions": str(args.out), "wall_s": round(time.monotonic() - t0, 1)})
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
