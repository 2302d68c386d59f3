"""The processes of a run: a ROS domain id leased per run (a lock file, so concurrent runs never
share one), the nodes started and stopped (SIGINT, then SIGTERM, then SIGKILL), waiting on them,
and the Fast DDS shared memory they leave behind (pure, no ROS)."""

from __future__ import annotations

import ctypes
import errno
import fcntl
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO
from .orchestrate_config import OrchestrationError

DOMAIN_IDS = range(1, 102)  # ids whose DDS ports are valid on Linux; 0 is left to the user
DOMAIN_LOCK_DIR = Path(tempfile.gettempdir()) / 'crowd_ros_domains'
LOG_TAIL_LINES = 20
POLL_S = 0.05
SHM_DIR = Path('/dev/shm')
PR_SET_PDEATHSIG = 1  # prctl option (linux/prctl.h)


class NodeDied(OrchestrationError):
    """A node exited before its time."""

    def __init__(self, name: str, returncode: int, log_tail: str) -> None:
        super().__init__(f'node {name} exited early with code {returncode}; its log ends:\n'
                         f'{log_tail}')
        self.name = name
        self.returncode = returncode


# ---- domain ids ---------------------------------------------------------------------------

class DomainLease:
    """Holds one ROS_DOMAIN_ID through an exclusive lock file until released (or exit)."""

    def __init__(self, domain_id: int, handle: IO[str]) -> None:
        self.domain_id = domain_id
        self._handle: IO[str] | None = handle

    def fileno(self) -> int:
        """The lock file's descriptor: a child that inherits it holds the id too."""
        assert self._handle is not None
        return self._handle.fileno()

    def release(self) -> None:
        """Give the id back."""
        if self._handle is not None:
            self._handle.close()  # closing drops the flock
            self._handle = None

    def __enter__(self) -> DomainLease:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def allocate_domain_id(ids: Sequence[int] = DOMAIN_IDS,
                       lock_dir: Path = DOMAIN_LOCK_DIR) -> DomainLease:
    """Lease a domain id no other live holder has (the kernel drops a dead holder's lock).

    Starting at a pid-dependent place spreads concurrent runs over the ids.
    """
    lock_dir.mkdir(parents=True, exist_ok=True)
    start = os.getpid() % len(ids)
    for domain_id in list(ids[start:]) + list(ids[:start]):
        handle = (lock_dir / f'{domain_id}.lock').open('a')
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            handle.close()
            if err.errno in (errno.EAGAIN, errno.EACCES):
                continue
            raise
        return DomainLease(domain_id, handle)
    msg = f'no free ROS domain id in {ids[0]}..{ids[-1]} (locks in {lock_dir})'
    raise OrchestrationError(msg)


# ---- processes ----------------------------------------------------------------------------

@dataclass
class NodeProcess:
    """A started node and where its output goes."""

    name: str
    process: subprocess.Popen[bytes]
    log_path: Path

    def tail(self, lines: int = LOG_TAIL_LINES) -> str:
        """The last ``lines`` lines of the node's log."""
        return log_tail(self.log_path, lines)


def log_tail(path: Path, lines: int = LOG_TAIL_LINES) -> str:
    """The last ``lines`` lines of a text file ('' when it is missing)."""
    try:
        text = path.read_text(errors='replace')
    except OSError:
        return ''
    return '\n'.join(text.splitlines()[-lines:])


def node_command(module: str, name: str, params_file: Path) -> list[str]:
    """The command line of one node."""
    return [sys.executable, '-m', module, '--ros-args', '--params-file', str(params_file),
            '-r', f'__node:={name}']


def _die_with_parent() -> None:
    """In the child before exec: get SIGTERM when the orchestrator dies (Linux)."""
    ctypes.CDLL(None).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def start_node(name: str, command: Sequence[str], log_path: Path, env: Mapping[str, str],
               keep_fds: Sequence[int] = ()) -> NodeProcess:
    """Start a node in its own session (so a terminal's Ctrl-C reaches only us), its stdout
    and stderr going to ``log_path``. ``keep_fds`` are inherited: the domain lease's lock
    stays held while any node of the run lives, even if the orchestrator is killed."""
    log_path.parent.mkdir(parents=True, exist_ok=True)
    with log_path.open('wb') as log:
        process = subprocess.Popen(list(command), stdin=subprocess.DEVNULL, stdout=log,
                                   stderr=subprocess.STDOUT, env=dict(env),
                                   start_new_session=True, pass_fds=tuple(keep_fds),
                                   preexec_fn=_die_with_parent)
    return NodeProcess(name, process, log_path)


def stop_node(node: NodeProcess, grace_s: float) -> str:
    """Stop a node: SIGINT, then SIGTERM, then SIGKILL, each after ``grace_s``.

    Returns what ended it: 'exited' (it was gone already), 'SIGINT', 'SIGTERM' or 'SIGKILL'.
    """
    if node.process.poll() is not None:
        return 'exited'
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        try:
            node.process.send_signal(sig)
        except ProcessLookupError:
            pass
        try:
            node.process.wait(timeout=grace_s if sig != signal.SIGKILL else None)
        except subprocess.TimeoutExpired:
            continue
        return sig.name
    raise AssertionError('unreachable: SIGKILL always ends a process')


def check_alive(nodes: Sequence[NodeProcess]) -> None:
    """Raise NodeDied for the first node that has exited."""
    for node in nodes:
        code = node.process.poll()
        if code is not None:
            raise NodeDied(node.name, code, node.tail())


def wait_until(done: Callable[[], bool], watched: Sequence[NodeProcess], timeout_s: float,
               what: str | Callable[[], str]) -> None:
    """Poll ``done`` until true; raise NodeDied if a watched node exits, or a timeout
    naming ``what`` (a callable is asked at that moment)."""
    deadline = time.monotonic() + timeout_s
    while True:
        check_alive(watched)
        if done():
            return
        if time.monotonic() > deadline:
            msg = f'timed out after {timeout_s:.0f} s waiting for ' + (
                what() if callable(what) else what)
            raise OrchestrationError(msg)
        time.sleep(POLL_S)


def node_env(domain_id: int) -> dict[str, str]:
    """The environment of every node of a run in ``domain_id``."""
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1', RCUTILS_COLORIZED_OUTPUT='0')
    return env


def clean_shared_memory() -> str:
    """Remove Fast DDS shared-memory segments no live process uses; returns a status line."""
    beside = Path(sys.executable).parent / 'fastdds'
    tool = str(beside) if beside.exists() else shutil.which('fastdds')
    if tool is None:
        return 'shared memory: fastdds tool not found, nothing cleaned'
    before = _shm_files()
    try:
        done = subprocess.run([tool, 'shm', 'clean'], capture_output=True, text=True,
                              timeout=60, check=False)
    except (OSError, subprocess.TimeoutExpired) as err:
        return f'shared memory: fastdds shm clean failed: {err}'
    if done.returncode != 0:
        return f'shared memory: fastdds shm clean exited {done.returncode}'
    left = _shm_files()
    # Say what is left: segments of live processes (other runs) stay, and so may a killed node's.
    return (f'shared memory: removed {len(before - left)} Fast DDS segments, {len(left)} left '
            f'(in use by live processes, or not removable)')


def _shm_files() -> set[str]:
    try:
        return {p.name for p in SHM_DIR.iterdir() if p.name.startswith('fastrtps_')}
    except OSError:
        return set()
