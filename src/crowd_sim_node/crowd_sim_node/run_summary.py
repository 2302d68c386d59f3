"""Summary lines of a finished run, read from its bag alone (the orchestrator prints them)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from personality_estimator import metrics

from . import bag


def _pen(p: object) -> list[float]:
    return [p.p, p.e, p.n]  # type: ignore[attr-defined]


def estimation_summary(bag_path: Path) -> list[str]:
    """Category accuracy, PE and mean belief entropy of everyone's latest belief, against ground truth."""
    truth: dict[int, tuple[str, list[float]]] = {}
    latest: dict[int, object] = {}
    for topic, _, msg in bag.read_messages(bag_path, ["crowd/ground_truth", "personality/beliefs"]):
        if topic == "crowd/ground_truth":
            truth = {h.track_id: (h.category, _pen(h.pen_expressed)) for h in msg.humans}
        else:
            latest.update((b.track_id, b) for b in msg.beliefs)
    if not latest:
        return ["estimation: no personality beliefs in the bag"]
    rows = [b for b in latest.values() if b.track_id in truth]
    if not rows:
        return ["estimation: no belief matches a ground-truth track id"]
    expected = np.array([_pen(b.expected_pen) for b in rows])
    true_pen = np.array([truth[b.track_id][1] for b in rows])
    categories = np.array([metrics.true_category_index(*truth[b.track_id][:1], np.array(truth[b.track_id][1]))
                           for b in rows])
    entropy = np.array([b.entropy_nats for b in rows])
    updates = np.array([b.num_updates for b in rows])
    return [
        f"estimation: {len(rows)} of {len(truth)} people seen (median {int(np.median(updates))} updates each); "
        "their latest beliefs:",
        f"estimation: category accuracy {metrics.category_accuracy(expected, categories):.1%}, "
        f"PE {metrics.prediction_error(expected, true_pen).mean():.4f}, mean belief entropy {entropy.mean():.3f} nats",
    ]
