"""A run's config: the ``run:`` section and the nodes' parameters, loaded with overlays, checked
against the nodes' declared parameters, and written as the ROS parameters file (pure, no ROS)."""

from __future__ import annotations

import copy
import datetime
import importlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from crowd_bags import bag
from crowd_wiring import topics

from .errors import CrowdToolsError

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
COMMAND_TOPIC, STAMPED_COMMAND = topics.CMD_VEL, 'geometry_msgs/msg/TwistStamped'
WORKSPACE_PACKAGES = ('crowd_sim_node', 'crowd_bags', 'personality_estimator', 'active_planner', 'crowd_adapters',
                      'crowd_study')
ROS_PARAMETERS = {'use_sim_time': False, 'start_type_description_service': True}   # every rclpy node has them
PARAMS_KEY = 'ros__parameters'


class OrchestrationError(CrowdToolsError):
    """A bad run config or a run that failed; the message names the key or the node."""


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
