"""Pair each tracked-agents message with the robot odometry of the same instant.

The node and the offline replay both use this, so that replaying a bag feeds the estimator
exactly what it saw online. A tracks message is released once the odometry of its stamp
is there, or once anything later has arrived (then it gets the latest earlier odometry, or
None when there is none); `drain` releases everything at the end of a bag or on a timer.
`StampedStore` (the last messages of a topic by stamp) serves the planner node too.
"""

from __future__ import annotations

from collections import OrderedDict, deque
from typing import Generic, TypeVar

# the node's log line for each tracks message released by its odometry wait (a lock-step run counts them)
ODOMETRY_LATE_LINE = "paired with the latest earlier odometry"

T = TypeVar("T")  # the tracks message type
D = TypeVar("D")  # the odometry message type
V = TypeVar("V")  # a stored value


class StampedStore(Generic[V]):
    """The last `keep` values of a topic by stamp (s), oldest dropped first."""

    def __init__(self, keep: int) -> None:
        self.keep = keep
        self._values: OrderedDict[float, V] = OrderedDict()

    def add(self, stamp_s: float, value: V) -> None:
        self._values[stamp_s] = value
        while len(self._values) > self.keep:
            self._values.popitem(last=False)

    def __contains__(self, stamp_s: object) -> bool:
        return stamp_s in self._values

    def __len__(self) -> int:
        return len(self._values)

    def later_than(self, stamp_s: float) -> bool:
        """Whether a value of a later stamp is stored."""
        return any(s > stamp_s for s in self._values)

    def at_or_before(self, stamp_s: float) -> V | None:
        """The value of `stamp_s`, else of the latest earlier stamp, else None."""
        if stamp_s in self._values:
            return self._values[stamp_s]
        earlier = [s for s in self._values if s < stamp_s]
        return self._values[max(earlier)] if earlier else None

    def newest(self) -> V | None:
        return next(reversed(self._values.values())) if self._values else None


class OdometryPairing(Generic[T, D]):
    def __init__(self, keep: int = 200) -> None:
        self._odometry: StampedStore[D] = StampedStore(keep)
        self._pending: deque[tuple[float, T]] = deque()

    def add_odometry(self, stamp_s: float, odometry: D) -> list[tuple[T, D | None]]:
        self._odometry.add(stamp_s, odometry)
        return self._release(final=False)

    def add_tracks(self, stamp_s: float, tracks: T) -> list[tuple[T, D | None]]:
        self._pending.append((stamp_s, tracks))
        return self._release(final=False)

    def drain(self) -> list[tuple[T, D | None]]:
        """Release every pending tracks message with the best odometry there is."""
        return self._release(final=True)

    @property
    def num_pending(self) -> int:
        return len(self._pending)

    def _release(self, final: bool) -> list[tuple[T, D | None]]:
        out: list[tuple[T, D | None]] = []
        while self._pending:
            stamp, tracks = self._pending[0]
            later = len(self._pending) > 1 or self._odometry.later_than(stamp)
            if stamp not in self._odometry and not (later or final):
                break
            self._pending.popleft()
            out.append((tracks, self._odometry.at_or_before(stamp)))
        return out
