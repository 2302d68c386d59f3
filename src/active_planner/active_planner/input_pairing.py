"""Which tracks and beliefs the planner node plans each odometry on (ROS-free; messages are opaque).

lockstep (the simulator): every odometry waits, in stamp order, until the tracks and beliefs of
its own stamp are there (without any beliefs yet, none are waited for) and, where the grid is
waited for, the estimator's personality grid has come, or until its wait is over; it is then
planned on the latest tracks and beliefs at or before its stamp, and a step whose inputs were
not all there is flagged. latest (a live robot): only the newest odometry,
tracks and beliefs are kept; an odometry replaced before it was planned is dropped and counted.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any, NamedTuple

import numpy as np
from personality_estimator.pairing import StampedStore

KEPT_STAMPS = 200   # lockstep: inputs kept for odometries still waiting


class ReadyOdometry(NamedTuple):
    stamp_s: float
    odometry: Any
    arrived_s: float     # wall clock (time.perf_counter) when it arrived
    complete: bool       # its own stamp's tracks (and beliefs, once any came, and the grid) were there


class PlannerInputs:
    """The node's inputs between plans, paired by `sync`."""

    def __init__(self, live: bool, kept_stamps: int = KEPT_STAMPS, wait_for_grid: bool = False) -> None:
        self.live = live
        self.have_grid = not wait_for_grid     # lockstep: set once the estimator's grid came
        keep = 1 if live else kept_stamps
        self.tracks: StampedStore[Any] = StampedStore(keep)
        self.beliefs: StampedStore[dict[int, np.ndarray]] = StampedStore(keep)
        self._pending: OrderedDict[float, tuple[Any, float]] = OrderedDict()          # lockstep: in arrival order
        self._newest_odometry: tuple[float, Any, float] | None = None                # latest
        self.dropped_odometries = 0                                                   # latest

    def add_odometry(self, stamp_s: float, odometry: Any, arrived_s: float) -> None:
        if not self.live:
            self._pending[stamp_s] = (odometry, arrived_s)
            return
        if self._newest_odometry is not None:
            self.dropped_odometries += 1
        self._newest_odometry = (stamp_s, odometry, arrived_s)

    def next_ready(self, now_s: float | None, wait_s: float) -> ReadyOdometry | None:
        """lockstep: the oldest waiting odometry whose inputs are there, or whose wait is over at
        `now_s` (None: only complete ones), taken from the queue; None while it must wait."""
        if not self._pending:
            return None
        stamp, (odometry, arrived) = next(iter(self._pending.items()))
        complete = self.have_grid and stamp in self.tracks and (stamp in self.beliefs or not len(self.beliefs))
        if not complete and not (now_s is not None and now_s - arrived > wait_s):
            return None
        del self._pending[stamp]
        return ReadyOdometry(stamp, odometry, arrived, complete)

    def take_newest(self) -> ReadyOdometry | None:
        """latest: the newest odometry not planned yet, taken."""
        if self._newest_odometry is None:
            return None
        stamp, odometry, arrived = self._newest_odometry
        self._newest_odometry = None
        return ReadyOdometry(stamp, odometry, arrived, True)

    def for_stamp(self, stamp_s: float) -> tuple[Any | None, dict[int, np.ndarray] | None]:
        """The tracks and beliefs to plan the odometry of `stamp_s` on (None: none yet)."""
        if self.live:
            return self.tracks.newest(), self.beliefs.newest()
        return self.tracks.at_or_before(stamp_s), self.beliefs.at_or_before(stamp_s)
