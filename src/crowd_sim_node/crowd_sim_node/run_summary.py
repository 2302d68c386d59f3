"""Summary lines of a finished run, read from its bag alone (the orchestrator prints them)."""

from __future__ import annotations

from pathlib import Path

from . import bag, evaluate


def estimation_summary(bag_path: Path) -> list[str]:
    """Category accuracy, PE and mean belief entropy of everyone believed about, against ground truth."""
    counts = bag.message_counts(bag_path)
    if not counts.get(evaluate.BELIEFS) or not counts.get(evaluate.GROUND_TRUTH):
        return ["estimation: no personality beliefs and ground truth in the bag"]
    data = evaluate.load_run(bag_path)
    s = evaluate.summarize(data, evaluate.step_metrics(data))
    return [
        f"estimation: {s['num_believed']} of {s['num_humans']} people seen; their latest beliefs:",
        f"estimation: category accuracy {s['accuracy_seen']:.1%}, PE {s['pe_seen']:.4f}, "
        f"mean belief entropy {s['be_seen']:.3f} nats",
    ]
