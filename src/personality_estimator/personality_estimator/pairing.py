"""Pair each tracked-agents message with the robot odometry of the same instant.

The node and the offline replay both use this, so that replaying a bag feeds the estimator
exactly what it saw online. A tracks message is released once the odometry of its stamp
is there, or once anything later has arrived (then it gets the latest earlier odometry, or
None when there is none); `drain` releases everything at the end of a bag or on a timer.
"""

from __future__ import annotations

from collections import OrderedDict, deque
from typing import Any, Generic, TypeVar

T = TypeVar("T")  # the tracks message type
D = TypeVar("D")  # the odometry message type


class OdometryPairing(Generic[T, D]):
    def __init__(self, keep: int = 200) -> None:
        self.keep = keep
        self._odometry: OrderedDict[float, D] = OrderedDict()
        self._pending: deque[tuple[float, T]] = deque()

    def add_odometry(self, stamp_s: float, odometry: D) -> list[tuple[T, D | None]]:
        self._odometry[stamp_s] = odometry
        while len(self._odometry) > self.keep:
            self._odometry.popitem(last=False)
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
            later = len(self._pending) > 1 or any(s > stamp for s in self._odometry)
            if stamp not in self._odometry and not (later or final):
                break
            self._pending.popleft()
            out.append((tracks, self._odometry.get(stamp, self._latest_before(stamp))))
        return out

    def _latest_before(self, stamp: float) -> Any:
        earlier = [s for s in self._odometry if s < stamp]
        return self._odometry[max(earlier)] if earlier else None
