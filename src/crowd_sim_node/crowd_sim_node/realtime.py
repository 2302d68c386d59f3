"""How well a real-time simulation keeps its rate and how fast its robot is answered (pure).

The simulator notes the wall time of each tick it publishes and of the first command after
it; a tick without a command before the next one is unanswered. `behind` says when the
recent ticks come slower than the target rate (the world then runs slow, not just late).
"""

from __future__ import annotations

from collections import deque

import numpy as np

RECENT_TICKS = 20          # the achieved rate is judged over this many recent ticks
BEHIND_RATIO = 0.9         # slower than this share of the target rate counts as falling behind


class RealtimeStats:
    def __init__(self, target_rate_hz: float) -> None:
        self.target_rate_hz = target_rate_hz
        self.tick_wall_s: list[float] = []
        self.latencies_s: list[float] = []
        self.unanswered = 0
        self._answered = True
        self._recent: deque[float] = deque(maxlen=RECENT_TICKS)

    def tick(self, wall_s: float) -> None:
        """A tick was published at `wall_s` (monotonic)."""
        if self.tick_wall_s and not self._answered:
            self.unanswered += 1
        self.tick_wall_s.append(wall_s)
        self._recent.append(wall_s)
        self._answered = False

    def command(self, wall_s: float) -> None:
        """A command arrived at `wall_s`; the first after a tick answers it."""
        if self.tick_wall_s and not self._answered:
            self.latencies_s.append(wall_s - self.tick_wall_s[-1])
            self._answered = True

    def recent_rate_hz(self) -> float:
        if len(self._recent) < 2:
            return self.target_rate_hz
        return (len(self._recent) - 1) / max(self._recent[-1] - self._recent[0], 1e-9)

    def behind(self) -> bool:
        return len(self._recent) == RECENT_TICKS and self.recent_rate_hz() < BEHIND_RATIO * self.target_rate_hz

    def summary(self) -> dict[str, float]:
        """Achieved rate, command latency p50 / p95 (s) and unanswered ticks over the whole run."""
        ticks = np.asarray(self.tick_wall_s)
        rate = (len(ticks) - 1) / (ticks[-1] - ticks[0]) if len(ticks) > 1 and ticks[-1] > ticks[0] else float("nan")
        latencies = np.asarray(self.latencies_s)
        p50, p95 = (np.percentile(latencies, [50, 95]) if len(latencies) else (float("nan"), float("nan")))
        return {"target_rate_hz": self.target_rate_hz, "achieved_rate_hz": float(rate), "ticks": len(ticks),
                "latency_p50_s": float(p50), "latency_p95_s": float(p95), "unanswered_ticks": self.unanswered}

    def line(self) -> str:
        s = self.summary()
        return (f"realtime: {s['achieved_rate_hz']:.2f} Hz achieved of {s['target_rate_hz']:.2f} Hz over {s['ticks']} "
                f"ticks; command latency p50 {s['latency_p50_s']:.3f} s, p95 {s['latency_p95_s']:.3f} s; "
                f"{s['unanswered_ticks']} ticks unanswered")
