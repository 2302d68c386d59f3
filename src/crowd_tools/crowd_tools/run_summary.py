"""Summary lines of a finished run, read from its bag alone (the orchestrator prints them)."""

from __future__ import annotations

import math
from pathlib import Path

from crowd_bags import bag

from . import evaluate, run_data


def estimation_summary(bag_path: Path) -> list[str]:
    """Category accuracy, PE and mean belief entropy of everyone believed about, against ground truth."""
    counts = bag.message_counts(bag_path)
    if not counts.get(run_data.BELIEFS) or not counts.get(run_data.GROUND_TRUTH):
        return ["estimation: no personality beliefs and ground truth in the bag"]
    data = run_data.load_run(bag_path)
    s = evaluate.summarize(data, evaluate.step_metrics(data))
    if not s['num_believed']:
        return [f"estimation: nobody was seen in {len(data.steps)} steps, so no one has a belief"]
    if s['accuracy_seen'] is None or not math.isfinite(s['accuracy_seen']):
        return [f"estimation: {s['num_believed']} of {s['num_humans']} people seen, none of them scored yet "
                "(a belief needs two consecutive steps)"]
    return [
        f"estimation: {s['num_believed']} of {s['num_humans']} people seen; their latest beliefs:",
        f"estimation: category accuracy {s['accuracy_seen']:.1%}, PE {s['pe_seen']:.4f}, "
        f"mean belief entropy {s['be_seen']:.3f} nats",
    ]
