"""How well a real-time simulation keeps its rate and how fast its robot is answered (pure).

The simulator notes the wall time of each tick it publishes and of the first command that
answers it; a tick without an answer before the next one is unanswered. A stamped command
(TwistStamped) names the tick it answers, so a late answer to an older tick counts as late,
not as a fast answer to the current one; an unstamped one answers the current tick. `behind`
says when the recent ticks come slower than the target rate (the world then runs slow).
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
        self.late = 0                # stamped commands answering an older tick
        self._answered = True
        self._current: object = None
        self._keys: dict[object, float] = {}
        self._recent: deque[float] = deque(maxlen=RECENT_TICKS)

    def tick(self, wall_s: float, key: object = None) -> None:
        """A tick was published at `wall_s` (monotonic); `key` (its stamp) is what a stamped command names."""
        if self.tick_wall_s and not self._answered:
            self.unanswered += 1
        self.tick_wall_s.append(wall_s)
        self._current = key
        self._keys[key] = wall_s
        if len(self._keys) > 4 * RECENT_TICKS:
            self._keys.pop(next(iter(self._keys)))
        self._recent.append(wall_s)
        self._answered = False

    def command(self, wall_s: float, key: object = None) -> None:
        """A command arrived at `wall_s`: for the tick `key` names, else for the current tick."""
        if not self.tick_wall_s:
            return
        if key is not None and key != self._current:
            self.late += 1
            if key in self._keys:
                self.latencies_s.append(wall_s - self._keys[key])
            return
        if not self._answered:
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
                "latency_p50_s": float(p50), "latency_p95_s": float(p95), "unanswered_ticks": self.unanswered,
                "late_commands": self.late}

    def line(self) -> str:
        s = self.summary()
        return (f"realtime: {s['achieved_rate_hz']:.2f} Hz achieved of {s['target_rate_hz']:.2f} Hz over {s['ticks']} "
                f"ticks; command latency p50 {s['latency_p50_s']:.3f} s, p95 {s['latency_p95_s']:.3f} s; "
                f"{s['unanswered_ticks']} ticks unanswered, {s['late_commands']} late commands")
