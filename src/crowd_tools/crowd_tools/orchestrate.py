"""crowd_run: start one graph of the project, run it, stop it and collect the run.

    python -m crowd_tools.orchestrate [--config config/default.yaml] [--steps N]
        [--seed S] [--name NAME] [--scenario room] [--humans N] [--set node.param=value]...

The config has a ``run:`` section and one ``<node>: ros__parameters:`` section per node
(``config/default.yaml`` documents every key). Each run gets ``<out-dir>/<name>/`` with
``params.yaml`` (the ROS parameters file the nodes get), ``run.yaml`` (resolved config,
seed, git commit, date, outcome), ``bag/`` and ``logs/<node>.log``.

A run holds its own ROS_DOMAIN_ID (a lock file under /tmp, so concurrent runs never share
one) with discovery on localhost, starts the nodes in order, waits until the graph is
connected, calls the sim's ``sim/start``, waits for the sim to exit after ``steps`` steps,
stops every node (SIGINT, then SIGTERM, then SIGKILL), recovers the bag when the recorder
had to be killed, removes Fast DDS shared memory left behind and prints a summary.

The config, domain and process helpers are pure; rclpy is imported only where the graph is
probed, so they test without ROS.
"""

from __future__ import annotations

import argparse
import copy
import ctypes
import datetime
import importlib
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
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import IO, Any

import yaml

from crowd_bags import bag
from crowd_wiring import topics

from .run_summary import estimation_summary
from .errors import CrowdToolsError

REPO_CONFIG = Path(__file__).resolve().parents[3] / 'config' / 'default.yaml'
DOMAIN_IDS = range(1, 102)  # ids whose DDS ports are valid on Linux; 0 is left to the user
DOMAIN_LOCK_DIR = Path(tempfile.gettempdir()) / 'crowd_ros_domains'
LOG_TAIL_LINES = 20
POLL_S = 0.05
GRAPH_SETTLE_S = 0.5  # the graph must be connected and unchanged this long before the start
START_RETRY_S = 0.2  # between calls of a start service that refused
DRAIN_S = 0.5  # after the sim exits, time for its last messages to reach the recorder
EXIT_FAILED = 1
EXIT_CONFIG = 2
EXIT_INTERRUPTED = 130
RUN_DEFAULTS: dict[str, Any] = {
    'name': '{scenario}-n{humans}-seed{seed}-{time}',
    'steps': 300,
    'seed': 0,
    'scenario': 'room',
    'humans': 10,
    'sim': 'sim_node',
    'recorder': 'recorder',
    'timeout_s': 600.0,
    'graph_timeout_s': 60.0,
    'stop_grace_s': 5.0,
}
RUN_KEYS = frozenset(RUN_DEFAULTS) | {'nodes', 'record'}
PER_PERSON_TOPIC = topics.BELIEFS
SHM_DIR = Path('/dev/shm')
COMMAND_TOPIC, STAMPED_COMMAND = topics.CMD_VEL, 'geometry_msgs/msg/TwistStamped'
PLANNER_DIAGNOSTICS = topics.DIAGNOSTICS
LOCKSTEP_TIMEOUT_LINE = 'stepping with the last command'   # the sim's line for each lock-step timeout
WORKSPACE_PACKAGES = ('crowd_sim_node', 'crowd_bags', 'personality_estimator', 'active_planner', 'crowd_adapters',
                      'crowd_study')
ROS_PARAMETERS = {'use_sim_time': False, 'start_type_description_service': True}   # every rclpy node has them
PARAMS_KEY = 'ros__parameters'
SIM_START_SERVICE = topics.SIM_START  # relative, so /sim/start in our graph
PR_SET_PDEATHSIG = 1  # prctl option (linux/prctl.h)


class OrchestrationError(CrowdToolsError):
    """A bad run config or a run that failed; the message names the key or the node."""


class NodeDied(OrchestrationError):
    """A node exited before its time."""

    def __init__(self, name: str, returncode: int, log_tail: str) -> None:
        super().__init__(f'node {name} exited early with code {returncode}; its log ends:\n'
                         f'{log_tail}')
        self.name = name
        self.returncode = returncode


@dataclass(frozen=True)
class NodeSpec:
    """One node of the run: its ROS name and the module run as ``python -m``."""

    name: str
    module: str


@dataclass(frozen=True)
class RunConfig:
    """A validated run: the ``run:`` section and each node's parameters as configured."""

    name: str
    steps: int
    seed: int
    scenario: str
    humans: int
    sim: str
    recorder: str
    timeout_s: float
    graph_timeout_s: float
    stop_grace_s: float
    nodes: tuple[NodeSpec, ...]
    record: tuple[bag.TopicSpec, ...]
    params: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)


# ---- config -------------------------------------------------------------------------------

def load_config(path: Path, _seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """Read a run config file (YAML mapping). One with ``extends: FILE`` (relative to it) is an
    overlay: ``overlay(FILE's config, the rest of this one)``."""
    path = Path(path)
    if path.resolve() in _seen:
        msg = f'config {path}: extends itself (through {" -> ".join(str(p) for p in _seen)})'
        raise OrchestrationError(msg)
    try:
        raw = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:
        msg = f'config {path}: {err}'
        raise OrchestrationError(msg) from err
    if not isinstance(raw, dict):
        msg = f'config {path}: expected a mapping with a run: section'
        raise OrchestrationError(msg)
    base = raw.pop('extends', None)
    if base is None:
        return raw
    if not isinstance(base, str) or not base:
        msg = f'config {path}: extends: expected a file name, got {base!r}'
        raise OrchestrationError(msg)
    return overlay(load_config(path.parent / base, (*_seen, path.resolve())), raw)


def overlay(base: Mapping[str, Any], changes: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``changes`` laid over it: mappings merge key by key, any other value (a list,
    a scalar) replaces the base's, and ``null`` removes the key (e.g. a node's section)."""
    out = copy.deepcopy(dict(base))
    for key, value in changes.items():
        if value is None:
            out.pop(key, None)
        elif isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = overlay(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def apply_overrides(raw: Mapping[str, Any], run_values: Mapping[str, Any],
                    sets: Sequence[str] = ()) -> dict[str, Any]:
    """Return a copy of ``raw`` with ``run:`` values and ``node.param=value`` sets applied.

    A set's value is read as YAML (``3``, ``true``, ``[a, b]``); ``run.<key>=...`` sets the
    run section.
    """
    out = copy.deepcopy(dict(raw))
    run = out.setdefault('run', {})
    if not isinstance(run, dict):
        msg = 'run: must be a mapping'
        raise OrchestrationError(msg)
    run.update({k: v for k, v in run_values.items() if v is not None})
    for text in sets:
        target, sep, value_text = text.partition('=')
        section, dot, key = target.strip().partition('.')
        if not sep or not dot or not section or not key:
            msg = f"--set {text!r}: expected node.param=value"
            raise OrchestrationError(msg)
        value = yaml.safe_load(value_text) if value_text.strip() else ''
        if section == 'run':
            run[key] = value
        else:
            node = out.setdefault(section, {PARAMS_KEY: {}})
            if not isinstance(node, dict) or not isinstance(node.get(PARAMS_KEY, {}), dict):
                msg = f'{section}: must be a mapping with {PARAMS_KEY}:'
                raise OrchestrationError(msg)
            node.setdefault(PARAMS_KEY, {})[key] = value
    return out


def _typed(run: Mapping[str, Any], key: str, kind: type, minimum: float | None = None) -> Any:
    value = run.get(key, RUN_DEFAULTS.get(key))
    ok = isinstance(value, kind) and not isinstance(value, bool)
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value, ok = float(value), True
    if not ok or (minimum is not None and value < minimum):
        need = f'{kind.__name__}' + (f' >= {minimum}' if minimum is not None else '')
        msg = f'run.{key}: expected {need}, got {value!r}'
        raise OrchestrationError(msg)
    return value


def _nodes(value: Any) -> tuple[NodeSpec, ...]:
    if not isinstance(value, list) or not value:
        msg = 'run.nodes: expected a non-empty list of {name, module}'
        raise OrchestrationError(msg)
    nodes = []
    for i, item in enumerate(value):
        if not isinstance(item, dict) or set(item) != {'name', 'module'} or not all(
                isinstance(item[k], str) and item[k] for k in ('name', 'module')):
            msg = f'run.nodes[{i}]: expected {{name: ..., module: ...}}, got {item!r}'
            raise OrchestrationError(msg)
        nodes.append(NodeSpec(item['name'], item['module']))
    names = [n.name for n in nodes]
    if len(set(names)) != len(names):
        msg = f'run.nodes: node names must be unique, got {names}'
        raise OrchestrationError(msg)
    return tuple(nodes)


def _record(value: Any) -> tuple[bag.TopicSpec, ...]:
    if not isinstance(value, list) or not value:
        msg = "run.record: expected a non-empty list of 'topic:pkg/msg/Type'"
        raise OrchestrationError(msg)
    specs = []
    for i, text in enumerate(value):
        try:
            specs.append(bag.parse_topic_spec(str(text)))
        except bag.BagError as err:
            msg = f'run.record[{i}]: {err}'
            raise OrchestrationError(msg) from err
    return tuple(specs)


def parse_config(raw: Mapping[str, Any]) -> RunConfig:
    """Validate a raw config; errors name the bad key (``run.steps``, ``sim_node``...)."""
    run = raw.get('run')
    if not isinstance(run, dict):
        msg = 'run: missing, or not a mapping'
        raise OrchestrationError(msg)
    unknown = sorted(set(run) - RUN_KEYS)
    if unknown:
        msg = f'run.{unknown[0]}: unknown key; known: {", ".join(sorted(RUN_KEYS))}'
        raise OrchestrationError(msg)
    nodes = _nodes(run.get('nodes'))
    names = {n.name for n in nodes}
    params: dict[str, dict[str, Any]] = {}
    for section, body in raw.items():
        if section == 'run':
            continue
        if section not in names:
            msg = f'{section}: a parameter section for a node not in run.nodes'
            raise OrchestrationError(msg)
        if not isinstance(body, dict) or set(body) - {PARAMS_KEY}:
            msg = f'{section}: expected only a {PARAMS_KEY}: mapping'
            raise OrchestrationError(msg)
        values = body.get(PARAMS_KEY) or {}
        if not isinstance(values, dict):
            msg = f'{section}.{PARAMS_KEY}: expected a mapping'
            raise OrchestrationError(msg)
        for key, value in values.items():
            if isinstance(value, dict) or value is None:
                msg = f'{section}.{key}: expected a scalar or a list, got {value!r}'
                raise OrchestrationError(msg)
        params[section] = dict(values)
    config = RunConfig(
        name=_typed(run, 'name', str),
        steps=_typed(run, 'steps', int, 1),
        seed=_typed(run, 'seed', int, 0),
        scenario=_typed(run, 'scenario', str),
        humans=_typed(run, 'humans', int, 0),
        sim=_typed(run, 'sim', str),
        recorder=_typed(run, 'recorder', str),
        timeout_s=_typed(run, 'timeout_s', float, 0.0),
        graph_timeout_s=_typed(run, 'graph_timeout_s', float, 0.0),
        stop_grace_s=_typed(run, 'stop_grace_s', float, 0.0),
        nodes=nodes,
        record=_record(run.get('record')),
        params=params,
    )
    for key in ('sim', 'recorder'):
        if getattr(config, key) not in names:
            msg = f'run.{key}: {getattr(config, key)!r} is not in run.nodes'
            raise OrchestrationError(msg)
    if any(values.get('crowd_level') is True for values in params.values()):
        # Privacy mode publishes no per-person belief: waiting for its publisher would time the run out.
        config = replace(config, record=tuple(t for t in config.record if t.name != PER_PERSON_TOPIC))
    if any(values.get('command_type') == 'twist_stamped' for values in params.values()):
        # The recorder subscribes by type: a stamped command would go unheard (and the run never connect).
        config = replace(config, record=tuple(t._replace(msgtype=STAMPED_COMMAND) if t.name == COMMAND_TOPIC else t
                                              for t in config.record))
    return config


def checked_parameters(config: RunConfig, params: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """`params` with each node's names checked against the parameters its module declares
    (``PARAMETERS``; another package's module, or one without it, is not checked: importing
    a module runs it) and integers given for float
    parameters made floats, before anything starts. Raises OrchestrationError naming an
    unknown parameter and the closest known one."""
    from crowd_wiring.config import unknown_parameter

    out = {}
    for node in config.nodes:
        values = dict(params.get(node.name, {}))
        known = None
        if node.module.split('.')[0] in WORKSPACE_PACKAGES:
            try:
                known = getattr(importlib.import_module(node.module), 'PARAMETERS', None)
            except ImportError:
                pass              # starting it fails with its own message
        if known is not None:
            known = {**ROS_PARAMETERS, **known}
            for name, value in values.items():
                if name not in known:
                    raise OrchestrationError(f'{node.name}.{unknown_parameter(name, known, node.name)}')
                if isinstance(known[name], float) and isinstance(value, int) and not isinstance(value, bool):
                    values[name] = float(value)
        out[node.name] = values
    return out


def run_name(config: RunConfig, now: datetime.datetime) -> str:
    """Expand the run name template ({scenario} {humans} {seed} {steps} {time})."""
    try:
        name = config.name.format(scenario=config.scenario, humans=config.humans,
                                  seed=config.seed, steps=config.steps,
                                  time=now.strftime('%Y%m%d-%H%M%S'))
    except (KeyError, IndexError, ValueError) as err:
        msg = f'run.name: bad template {config.name!r}: {err}'
        raise OrchestrationError(msg) from err
    if not name or '/' in name or name.startswith('.'):
        msg = f'run.name: {name!r} is not a plain directory name'
        raise OrchestrationError(msg)
    return name


def node_parameters(config: RunConfig, bag_path: Path) -> dict[str, dict[str, Any]]:
    """Each node's final ROS parameters.

    The run's scenario, humans (``num_humans``) and seed go to the sim and to every other
    node whose section lists that parameter; the sim also gets ``max_steps = steps`` and
    ``autostart = false``; the recorder gets ``bag_path`` and ``topics``.
    """
    shared = {'scenario': config.scenario, 'num_humans': config.humans, 'seed': config.seed}
    out: dict[str, dict[str, Any]] = {}
    for node in config.nodes:
        params = dict(config.params.get(node.name, {}))
        for key, value in shared.items():
            if key in params or node.name == config.sim:
                params[key] = value
        if node.name == config.sim:
            params.update(max_steps=config.steps, autostart=False)
        if node.name == config.recorder:
            params.update(bag_path=str(bag_path),
                          topics=[f'{t.name}:{t.msgtype}' for t in config.record])
        out[node.name] = params
    return out


def params_file_text(params: Mapping[str, Mapping[str, Any]]) -> str:
    """The ROS parameters file for ``params`` (nodes with no parameter are left out)."""
    body = {name: {PARAMS_KEY: dict(values)} for name, values in params.items() if values}
    text: str = yaml.safe_dump(body, sort_keys=False)
    return text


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


# ---- summary ------------------------------------------------------------------------------

def bag_summary(bag_path: Path) -> list[str]:
    """Steps, simulated duration and messages per topic of a run's bag."""
    counts = bag.message_counts(bag_path)
    lines = []
    if topics.CLOCK in counts:
        stamps = [t for _, t, _ in bag.read_messages(bag_path, [topics.CLOCK])]
        if stamps:
            lines.append(f'steps: {len(stamps) - 1}   simulated: '
                         f'{(stamps[-1] - stamps[0]) * 1e-9:.2f} s')
    width = max(len(t) for t in counts) if counts else 0
    lines += [f'  {topic:<{width}}  {count}' for topic, count in counts.items()]
    return lines


# Later features append hooks here; each gets the bag directory and returns summary lines.
SUMMARIES: list[Callable[[Path], list[str]]] = [bag_summary, estimation_summary]


# ---- the graph (rclpy) --------------------------------------------------------------------

class GraphProbe:
    """An rclpy node of its own context in the run's domain: graph checks and sim/start."""

    def __init__(self, domain_id: int) -> None:
        import rclpy  # ROS only here, so that the pure helpers above import without it
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('crowd_run', context=self.context, enable_rosout=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._clients: dict[str, Any] = {}

    def missing(self, config: RunConfig) -> list[str]:
        """What keeps the graph from being connected (empty when it is): every node present,
        every recorded topic published, and the recorder matched to each publisher."""
        present = set(self.node.get_node_names())
        gaps = [f'node {n.name} not in the graph' for n in config.nodes if n.name not in present]
        for topic in config.record:
            name = topic.name if topic.name.startswith('/') else f'/{topic.name}'
            if not self.node.get_publishers_info_by_topic(name):
                gaps.append(f'no publisher on {topic.name}')
            subscribers = {i.node_name for i in self.node.get_subscriptions_info_by_topic(name)}
            if config.recorder not in subscribers:
                gaps.append(f'{config.recorder} not subscribed to {topic.name}')
        if not gaps:
            ok, message = self.trigger(f'/{config.recorder}/ready', POLL_S * 20)
            if not ok:
                gaps.append(f'{config.recorder}: {message}')
        return gaps

    def snapshot(self) -> object:
        """Every node and every topic's publishing and subscribing nodes, comparable."""
        node = self.node
        topics = tuple(
            (name, tuple(sorted(i.node_name for i in node.get_publishers_info_by_topic(name))),
             tuple(sorted(i.node_name for i in node.get_subscriptions_info_by_topic(name))))
            for name, _ in sorted(node.get_topic_names_and_types()))
        return tuple(sorted(node.get_node_names())), topics

    def trigger(self, service: str, timeout_s: float) -> tuple[bool | None, str]:
        """Call a std_srvs/Trigger service: (success, message), or (None, why) when it is
        absent or does not answer within ``timeout_s``."""
        from std_srvs.srv import Trigger

        client = self._clients.get(service)
        if client is None:
            client = self._clients[service] = self.node.create_client(Trigger, service)
        if not client.wait_for_service(timeout_sec=timeout_s):
            return None, f'service {service} not available'
        future = client.call_async(Trigger.Request())
        self.executor.spin_until_future_complete(future, timeout_sec=timeout_s)
        response = future.result()
        if response is None:
            client.remove_pending_request(future)
            return None, f'no answer from {service} within {timeout_s:.1f} s'
        return bool(response.success), str(response.message)

    def start_sim(self, service: str, timeout_s: float) -> None:
        """Call the sim's start service, again while it refuses (a sim may refuse until its
        endpoints have matched their peers), until ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while True:
            ok, message = self.trigger(service, max(deadline - time.monotonic(), POLL_S))
            if ok:
                return
            if ok is None or time.monotonic() > deadline:
                msg = f'starting the sim failed: {message}'
                raise OrchestrationError(msg)
            time.sleep(START_RETRY_S)

    def close(self) -> None:
        """Leave the graph."""
        self.executor.shutdown()
        self.node.destroy_node()
        from rclpy.utilities import try_shutdown

        try_shutdown(context=self.context)


# ---- one run ------------------------------------------------------------------------------

def git_commit(where: Path) -> str:
    """The git commit of ``where`` ('+dirty' when the tree has changes), or 'unknown'."""
    def git(*args: str) -> str:
        done = subprocess.run(['git', '-C', str(where), *args], capture_output=True,
                              text=True, check=False, timeout=10)
        return done.stdout.strip() if done.returncode == 0 else ''
    try:
        commit = git('rev-parse', 'HEAD')
        dirty = git('status', '--porcelain', '--untracked-files=no')
    except (OSError, subprocess.TimeoutExpired):
        return 'unknown'
    return (commit + ('+dirty' if dirty else '')) if commit else 'unknown'


def _write_yaml(path: Path, data: Mapping[str, Any]) -> None:
    tmp = path.with_name(path.name + '.tmp')
    tmp.write_text(yaml.safe_dump(dict(data), sort_keys=False))
    tmp.replace(path)


class _Settled:
    """True once the graph has been connected, and unchanged, for GRAPH_SETTLE_S: nodes
    create their endpoints at start, so a still graph means none is still on its way."""

    def __init__(self, probe: GraphProbe, config: RunConfig) -> None:
        self.probe, self.config = probe, config
        self.snapshot: object = None
        self.since = 0.0

    def __call__(self) -> bool:
        snapshot = self.probe.snapshot()
        if snapshot != self.snapshot or self.probe.missing(self.config):
            self.snapshot, self.since = snapshot, time.monotonic()
            return False
        return time.monotonic() - self.since >= GRAPH_SETTLE_S


def run(config: RunConfig, out_dir: Path, record_info: Mapping[str, Any],
        say: Callable[[str], None] = print) -> int:
    """Run one graph end to end; returns the exit code (0 only when everything went well)."""
    now = datetime.datetime.now(datetime.timezone.utc)
    run_dir = out_dir / run_name(config, now)
    if run_dir.exists():
        msg = f'run directory {run_dir} exists; choose another --name'
        raise OrchestrationError(msg)
    bag_path = run_dir / 'bag'
    params = checked_parameters(config, node_parameters(config, bag_path.resolve()))
    (run_dir / 'logs').mkdir(parents=True)
    params_file = run_dir / 'params.yaml'
    params_file.write_text(params_file_text(params))
    code = EXIT_FAILED
    stops: dict[str, str] = {}
    started: list[NodeProcess] = []
    with allocate_domain_id() as lease:
        info = {'name': run_dir.name, 'date': now.isoformat(timespec='seconds'),
                'seed': config.seed, 'domain_id': lease.domain_id, **record_info,
                'nodes': {n.name: n.module for n in config.nodes}, 'params': params}
        _write_yaml(run_dir / 'run.yaml', info)
        say(f'run {run_dir} (ROS_DOMAIN_ID={lease.domain_id})')
        env = node_env(lease.domain_id)
        probe: GraphProbe | None = None
        try:
            for spec in config.nodes:
                started.append(start_node(
                    spec.name, node_command(spec.module, spec.name, params_file),
                    run_dir / 'logs' / f'{spec.name}.log', env, keep_fds=[lease.fileno()]))
            graph = probe = GraphProbe(lease.domain_id)
            wait_until(_Settled(graph, config), started,
                       config.graph_timeout_s,
                       lambda: f'the graph to connect: {"; ".join(graph.missing(config))}')
            graph.start_sim(SIM_START_SERVICE, config.graph_timeout_s)
            graph.close()
            probe = None
            t0 = time.monotonic()
            say(f'started {config.sim}: {config.steps} steps')
            sim = next(n for n in started if n.name == config.sim)
            others = [n for n in started if n is not sim]
            wait_until(lambda: sim.process.poll() is not None, others, config.timeout_s,
                       f'{config.sim} to finish {config.steps} steps')
            if sim.process.returncode != 0:
                raise NodeDied(sim.name, sim.process.returncode, sim.tail())
            wall_s = time.monotonic() - t0
            say(f'{config.sim} finished in {wall_s:.1f} s wall '
                f'({config.steps / max(wall_s, 1e-9):.1f} steps/s)')
            info['wall_s'] = round(wall_s, 3)
            time.sleep(DRAIN_S)
            code = 0
        except NodeDied as err:
            say(f'FAILED: {err}')
        except OrchestrationError as err:
            say(f'FAILED: {err}')
            for node in started:
                say(f'--- {node.name} log tail:\n{node.tail()}')
        except KeyboardInterrupt:
            say('interrupted: stopping the run')
            code = EXIT_INTERRUPTED
        finally:
            if probe is not None:
                probe.close()
            # The recorder goes last, so it gets everything the others sent.
            order = sorted(reversed(started), key=lambda n: n.name == config.recorder)
            for node in order:
                stops[node.name] = stop_node(node, config.stop_grace_s)
                say(f'stopped {node.name}: {stops[node.name]} '
                    f'(exit {node.process.returncode})')
            info['stops'] = stops
            info['exit_code'] = code
            _write_yaml(run_dir / 'run.yaml', info)
    say(clean_shared_memory())
    code = finish_bag(bag_path, stops.get(config.recorder), code, say)
    if bag_path.exists():
        info['faults'] = run_faults(bag_path, run_dir / 'logs' / f'{config.sim}.log')
        _write_yaml(run_dir / 'run.yaml', info)
        say(f"lock-step timeouts: {info['faults']['lockstep_timeouts']}   planner over budget: "
            f"{info['faults']['planner_over_budget']} of {info['faults']['planner_steps']} steps   "
            f"inputs late: {info['faults']['planner_inputs_late']}")
    return code


def run_faults(bag_path: Path, sim_log: Path) -> dict[str, int]:
    """What made a run depend on the machine: the sim's lock-step timeouts (steps taken without
    the command or the estimate, from its log), the planner's steps cut by its time budget and
    its lock-step steps planned without their stamp's tracks or beliefs."""
    try:
        timeouts = sum(LOCKSTEP_TIMEOUT_LINE in line for line in sim_log.read_text(errors='replace').splitlines())
    except OSError:
        timeouts = -1                                   # no log: unknown
    diagnostics = [m for _, _, m in bag.read_messages(bag_path, [PLANNER_DIAGNOSTICS])]
    return {'lockstep_timeouts': timeouts, 'planner_steps': len(diagnostics),
            'planner_over_budget': sum(bool(m.over_budget) for m in diagnostics),
            'planner_inputs_late': sum(bool(m.inputs_late) for m in diagnostics)}


def finish_bag(bag_path: Path, recorder_stop: str | None, code: int,
                say: Callable[[str], None]) -> int:
    """Recover the bag when the recorder did not close it, then print the summaries."""
    if not bag_path.exists():
        say(f'no bag at {bag_path}')
        return code or EXIT_FAILED
    if recorder_stop in ('SIGKILL', 'exited'):
        try:
            report = bag.recover_bag(bag_path)
        except bag.BagError as err:
            say(f'bag: {err}')
            return code or EXIT_FAILED
        if report.was_complete:
            say('bag: closed cleanly')
        else:
            say(f'bag recovered: kept {report.total} messages, dropped the last '
                f'{report.dropped_bytes} bytes')
    say(f'bag {bag_path}:')
    for hook in SUMMARIES:
        try:
            lines = hook(bag_path)
        except (bag.BagError, CrowdToolsError) as err:
            lines = [f'{getattr(hook, "__name__", "summary")}: {err}']
            code = code or EXIT_FAILED
        for line in lines:
            say(line)
    return code


# ---- command line -------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    """The command line of crowd_run."""
    parser = argparse.ArgumentParser(prog='crowd_run', description=__doc__.split('\n')[0])
    parser.add_argument('--config', type=Path, default=None,
                        help='run config (default: config/default.yaml)')
    parser.add_argument('--out-dir', type=Path, default=Path('bags'),
                        help='where run directories go (default: ./bags)')
    parser.add_argument('--steps', type=int, help='simulation steps (run.steps)')
    parser.add_argument('--seed', type=int, help='seed of every node that takes one (run.seed)')
    parser.add_argument('--name', help='run directory name or template (run.name)')
    parser.add_argument('--scenario', help='room, ring or ring3x (run.scenario)')
    parser.add_argument('--humans', type=int, help='number of simulated humans (run.humans)')
    parser.add_argument('--set', dest='sets', action='append', default=[],
                        metavar='NODE.PARAM=VALUE', help='set one parameter (repeatable)')
    return parser


def resolve_config_path(path: Path | None) -> Path:
    """``path``, else ./config/default.yaml, else the source tree's config/default.yaml."""
    if path is not None:
        return path
    local = Path('config') / 'default.yaml'
    return local if local.exists() else REPO_CONFIG


def main(argv: Sequence[str] | None = None) -> None:
    """Entry point of crowd_run."""
    from rclpy.utilities import remove_ros_args

    args = build_parser().parse_args(remove_ros_args(list(sys.argv if argv is None else
                                                          ['crowd_run', *argv]))[1:])
    signal.signal(signal.SIGTERM, signal.default_int_handler)  # SIGTERM stops like Ctrl-C
    config_path = resolve_config_path(args.config)
    try:
        raw = apply_overrides(load_config(config_path), {
            'steps': args.steps, 'seed': args.seed, 'name': args.name,
            'scenario': args.scenario, 'humans': args.humans}, args.sets)
        config = parse_config(raw)
        record_info = {'config_file': str(config_path), 'config': raw,
                       'git_commit': git_commit(config_path.resolve().parent),
                       'command': sys.argv if argv is None else ['crowd_run', *argv]}
        code = run(config, args.out_dir, record_info)
    except OrchestrationError as err:
        print(f'crowd_run: {err}', file=sys.stderr)
        code = EXIT_CONFIG
    sys.exit(code)


if __name__ == '__main__':
    main()
