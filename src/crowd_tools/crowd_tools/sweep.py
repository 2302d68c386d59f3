"""Where the runs of an experiment sweep execute: Dask distributed tasks (a local cluster by
default, or an existing scheduler), or a thread pool (tests, no cluster); the per-run lock
that keeps two sweeps into one folder off each other's runs.

Each engine calls ``on_start(run, host)`` in the driver when a task starts on a worker, so
the driver can count what is running where.
"""

from __future__ import annotations

import fcntl
import os
import socket
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import IO, Any, Protocol

START_TOPIC = 'crowd-sweep-start'
SCHEDULER_ENV = 'DASK_SCHEDULER_ADDRESS'

StartHook = Callable[[str, str], None]   # (run name, host)


def current_host() -> str:
    """This machine's name, with the Dask worker's address when called inside a task."""
    name = socket.gethostname()
    try:
        from distributed import get_worker
        return f'{name} {get_worker().address}'
    except (ImportError, ValueError):
        return name


class RunLock:
    """An exclusive ``flock`` on ``<run>.lock`` beside the run directory, held while the run
    executes; the kernel drops it when its holder dies, so a killed sweep leaves no stale lock."""

    def __init__(self, run_dir: Path) -> None:
        self.path = run_dir.with_name(run_dir.name + '.lock')
        self._handle: IO[str] | None = None

    def acquire(self) -> bool:
        """True when this process now holds the lock; False when another holder has it."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        handle = self.path.open('a+')
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            return False
        handle.truncate(0)
        handle.write(f'{current_host()} pid {os.getpid()}\n')  # who holds it, for a person looking
        handle.flush()
        self._handle = handle
        return True

    def release(self) -> None:
        if self._handle is not None:
            self._handle.close()
            self._handle = None


class Engine(Protocol):
    """Runs ``task(*args, announce)`` somewhere; ``announce(run, host)`` reaches ``on_start``."""

    where: str  # for the summary: which cluster ran the sweep

    def submit(self, task: Callable[..., Any], *args: Any, key: str) -> Any: ...

    def close(self) -> None: ...


class ThreadEngine:
    """Tasks in this process's threads: for the sweep logic's tests, without a cluster."""

    where = 'threads of this process'

    def __init__(self, jobs: int, on_start: StartHook) -> None:
        self._pool = ThreadPoolExecutor(max_workers=jobs)
        self._on_start = on_start

    def submit(self, task: Callable[..., Any], *args: Any, key: str) -> Future[Any]:
        return self._pool.submit(task, *args, self._on_start)

    def close(self) -> None:
        self._pool.shutdown(wait=True)


def announce_to_client(run: str, host: str) -> None:
    """A task's start, sent from its worker to the sweep's client as a Dask event."""
    from distributed import get_worker
    get_worker().log_event(START_TOPIC, {'run': run, 'host': host})


class DaskEngine:
    """Tasks on Dask distributed: the cluster at ``scheduler`` (an address such as
    tcp://host:8786), else a LocalCluster of ``jobs`` single-threaded worker processes."""

    def __init__(self, jobs: int, on_start: StartHook, scheduler: str | None = None) -> None:
        from distributed import Client, LocalCluster

        self._cluster: LocalCluster | None = None
        if scheduler:
            self.client = Client(scheduler)
            self.where = f'Dask scheduler {scheduler}'
        else:
            # One thread per worker: a run is a graph of processes that wants a core each, and
            # the ROS domain lease is per host, so workers in processes or threads both isolate.
            self._cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                                         dashboard_address=None)
            self.client = Client(self._cluster)
            self.where = f'Dask scheduler {self._cluster.scheduler_address} (local cluster)'
        self.client.subscribe_topic(START_TOPIC, lambda event: on_start(event[1]['run'], event[1]['host']))

    def submit(self, task: Callable[..., Any], *args: Any, key: str) -> Any:
        # pure=False and a key per attempt: a retry must run again, not return the first result.
        return self.client.submit(task, *args, announce_to_client, key=key, pure=False)

    def close(self) -> None:
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()
