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
import datetime
import os
import signal
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from crowd_bags import bag, recovery
from crowd_wiring import topics
from personality_estimator.pairing import ODOMETRY_LATE_LINE

from . import provenance
from .errors import CrowdToolsError
from .run_summary import estimation_summary
from .orchestrate_processes import (POLL_S, NodeDied, NodeProcess, allocate_domain_id, clean_shared_memory, node_command,
                             node_env, start_node, stop_node, wait_until)
from .orchestrate_config import (OrchestrationError, RunConfig, apply_overrides, checked_parameters, load_config, node_parameters,
                         params_file_text, parse_config, run_name)

REPO_CONFIG = Path(__file__).resolve().parents[3] / 'config' / 'default.yaml'
GRAPH_SETTLE_S = 0.5  # the graph must be connected and unchanged this long before the start
START_RETRY_S = 0.2  # between calls of a start service that refused
DRAIN_S = 0.5  # after the sim exits, time for its last messages to reach the recorder
EXIT_FAILED = 1
EXIT_CONFIG = 2
EXIT_INTERRUPTED = 130
PLANNER_DIAGNOSTICS = topics.DIAGNOSTICS
LOCKSTEP_TIMEOUT_LINE = 'stepping with the last command'   # the sim's line for each lock-step timeout
SIM_START_SERVICE = topics.SIM_START  # relative, so /sim/start in our graph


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
        info['faults'] = run_faults(bag_path, run_dir / 'logs', config.sim)
        _write_yaml(run_dir / 'run.yaml', info)
        say(f"lock-step timeouts: {info['faults']['lockstep_timeouts']}   planner over budget: "
            f"{info['faults']['planner_over_budget']} of {info['faults']['planner_steps']} steps   "
            f"inputs late: {info['faults']['planner_inputs_late']}   "
            f"odometry late: {info['faults']['estimator_odometry_late']}")
    return code


def run_faults(bag_path: Path, logs_dir: Path, sim: str) -> dict[str, int]:
    """What made a run depend on the machine: the sim's lock-step timeouts (steps taken without
    the command or the estimate, from its log), the planner's steps cut by its time budget and
    its lock-step steps planned without their stamp's tracks or beliefs, and the tracks the
    estimator paired with an earlier odometry once its wait ran out (from every node's log)."""
    logs = {}
    for log in sorted(logs_dir.glob('*.log')):
        try:
            logs[log.stem] = log.read_text(errors='replace').splitlines()
        except OSError:
            pass                                        # unreadable: as if missing
    # no simulator log: unknown
    timeouts = sum(LOCKSTEP_TIMEOUT_LINE in line for line in logs[sim]) if sim in logs else -1
    odometry_late = sum(ODOMETRY_LATE_LINE in line for lines in logs.values() for line in lines)
    diagnostics = [m for _, _, m in bag.read_messages(bag_path, [PLANNER_DIAGNOSTICS])]
    return {'lockstep_timeouts': timeouts, 'planner_steps': len(diagnostics),
            'planner_over_budget': sum(bool(m.over_budget) for m in diagnostics),
            'planner_inputs_late': sum(bool(m.inputs_late) for m in diagnostics),
            'estimator_odometry_late': odometry_late}


def finish_bag(bag_path: Path, recorder_stop: str | None, code: int,
                say: Callable[[str], None]) -> int:
    """Recover the bag when the recorder did not close it, then print the summaries."""
    if not bag_path.exists():
        say(f'no bag at {bag_path}')
        return code or EXIT_FAILED
    if recorder_stop in ('SIGKILL', 'exited'):
        try:
            report = recovery.recover_bag(bag_path)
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
                       'git_commit': provenance.code_commit(),
                       'command': sys.argv if argv is None else ['crowd_run', *argv]}
        code = run(config, args.out_dir, record_info)
    except OrchestrationError as err:
        print(f'crowd_run: {err}', file=sys.stderr)
        code = EXIT_CONFIG
    sys.exit(code)


if __name__ == '__main__':
    main()
