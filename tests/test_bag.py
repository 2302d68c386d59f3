"""rosbag2/MCAP bags: counts, embedded definitions, crash recovery, errors (no ROS needed)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from crowd_bags import bag, recovery
from crowd_bags.bag import BagError, BagWriter, TopicQos, TopicSpec

TYPESTORE = bag.make_typestore()
TYPES = TYPESTORE.types
TOPICS = [
    TopicSpec('/clock', 'rosgraph_msgs/msg/Clock'),
    TopicSpec('tracked_agents', 'crowd_msgs/msg/TrackedAgentArray'),
    TopicSpec('cmd_vel', 'geometry_msgs/msg/Twist'),
    TopicSpec('robot/scan', 'sensor_msgs/msg/LaserScan', TopicQos.SENSOR),
]
DT_NS = 250_000_000


def _time(ns: int) -> object:
    return TYPES['builtin_interfaces/msg/Time'](sec=ns // 10**9, nanosec=ns % 10**9)


def _vec(x: float, y: float) -> object:
    return TYPES['geometry_msgs/msg/Vector3'](x=x, y=y, z=0.0)


def _clock(ns: int) -> bytes:
    msg = TYPES['rosgraph_msgs/msg/Clock'](clock=_time(ns))
    return bytes(TYPESTORE.serialize_cdr(msg, 'rosgraph_msgs/msg/Clock'))


def _tracked(ns: int, num_agents: int) -> bytes:
    """A TrackedAgentArray with agents at distinct, checkable positions."""
    g = TYPES
    agents = []
    for i in range(num_agents):
        pose = g['geometry_msgs/msg/PoseWithCovariance'](
            pose=g['geometry_msgs/msg/Pose'](
                position=g['geometry_msgs/msg/Point'](x=float(i), y=ns * 1e-9, z=0.0),
                orientation=g['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0),
            ),
            covariance=np.zeros(36),
        )
        twist = g['geometry_msgs/msg/TwistWithCovariance'](
            twist=g['geometry_msgs/msg/Twist'](linear=_vec(0.5, 0.0), angular=_vec(0.0, 0.0)),
            covariance=np.zeros(36),
        )
        agents.append(g['crowd_msgs/msg/TrackedAgent'](
            track_id=i, pose=pose, twist=twist, radius_m=0.3))
    header = g['std_msgs/msg/Header'](stamp=_time(ns), frame_id='map')
    msg = g['crowd_msgs/msg/TrackedAgentArray'](header=header, agents=agents)
    return bytes(TYPESTORE.serialize_cdr(msg, 'crowd_msgs/msg/TrackedAgentArray'))


def _twist(vx: float) -> bytes:
    msg = TYPES['geometry_msgs/msg/Twist'](linear=_vec(vx, 0.0), angular=_vec(0.0, 0.1))
    return bytes(TYPESTORE.serialize_cdr(msg, 'geometry_msgs/msg/Twist'))


def _write_steps(path: Path, steps: int, **kwargs: float) -> dict[str, int]:
    with BagWriter(path, TOPICS, typestore=TYPESTORE, **kwargs) as writer:
        for k in range(steps):
            writer.write('/clock', k * DT_NS, _clock(k * DT_NS))
            writer.write('tracked_agents', k * DT_NS, _tracked(k * DT_NS, 3))
            writer.write('cmd_vel', k * DT_NS, _twist(0.01 * k))
        return writer.counts


def test_counts_equal_written(tmp_path: Path) -> None:
    counts = _write_steps(tmp_path / 'run', 57)
    assert counts == {'/clock': 57, 'tracked_agents': 57, 'cmd_vel': 57, 'robot/scan': 0}
    assert bag.message_counts(tmp_path / 'run') == counts
    meta = yaml.safe_load((tmp_path / 'run' / 'metadata.yaml').read_text())
    info = meta['rosbag2_bagfile_information']
    assert info['version'] == bag.ROSBAG2_VERSION
    assert info['message_count'] == 3 * 57
    assert info['duration']['nanoseconds'] == 56 * DT_NS
    assert {t['topic_metadata']['name']: t['message_count']
            for t in info['topics_with_message_count']} == counts


def test_reading_selected_topics_reads_only_those(tmp_path: Path) -> None:
    _write_steps(tmp_path / 'run', 5)
    assert {t for t, _, _ in bag.read_messages(tmp_path / 'run', ['cmd_vel'])} == {'cmd_vel'}
    assert list(bag.read_messages(tmp_path / 'run', ['not/recorded'])) == []


def test_definitions_embedded(tmp_path: Path) -> None:
    # read_messages decodes with a typestore built only from the definitions in the file.
    _write_steps(tmp_path / 'run', 5)
    got = list(bag.read_messages(tmp_path / 'run', ['tracked_agents']))
    assert [t for _, t, _ in got] == [k * DT_NS for k in range(5)]
    topic, _, msg = got[4]
    assert topic == 'tracked_agents'
    assert type(msg).__name__ == 'crowd_msgs__msg__TrackedAgentArray'
    assert msg.header.stamp.sec == 1 and msg.header.frame_id == 'map'
    assert [a.track_id for a in msg.agents] == [0, 1, 2]
    assert msg.agents[2].pose.pose.position.x == 2.0
    assert msg.agents[1].radius_m == 0.3


def test_metadata_is_current_while_writing(tmp_path: Path) -> None:
    writer = BagWriter(tmp_path / 'run', TOPICS, typestore=TYPESTORE, flush_period_s=1e-9)
    writer.open()
    for k in range(4):
        writer.write('cmd_vel', k, _twist(0.0))
    meta = yaml.safe_load((tmp_path / 'run' / 'metadata.yaml').read_text())
    assert meta['rosbag2_bagfile_information']['message_count'] == 4
    writer.close()
    writer.close()  # closing twice is harmless
    assert bag.message_counts(tmp_path / 'run')['cmd_vel'] == 4


def _markers(stamps_ns: list[int]) -> bytes:
    g = TYPES
    markers = [g['visualization_msgs/msg/Marker'](
        header=g['std_msgs/msg/Header'](stamp=_time(ns), frame_id='map'), ns='crowd', id=i,
        type=3, action=0,
        pose=g['geometry_msgs/msg/Pose'](
            position=g['geometry_msgs/msg/Point'](x=0.0, y=0.0, z=0.0),
            orientation=g['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0)),
        scale=_vec(0.6, 0.6), color=g['std_msgs/msg/ColorRGBA'](r=1.0, g=0.0, b=0.0, a=1.0),
        lifetime=g['builtin_interfaces/msg/Duration'](sec=0, nanosec=0), frame_locked=False,
        points=[], colors=[], texture_resource='', texture=g['sensor_msgs/msg/CompressedImage'](
            header=g['std_msgs/msg/Header'](stamp=_time(0), frame_id=''), format='',
            data=np.zeros(0, np.uint8)),
        uv_coordinates=[], text='', mesh_resource='',
        mesh_file=g['visualization_msgs/msg/MeshFile'](filename='', data=np.zeros(0, np.uint8)),
        mesh_use_embedded_materials=False) for i, ns in enumerate(stamps_ns)]
    msg = g['visualization_msgs/msg/MarkerArray'](markers=markers)
    return bytes(TYPESTORE.serialize_cdr(msg, 'visualization_msgs/msg/MarkerArray'))


def test_log_time_source_prefers_stamps() -> None:
    topics = [*TOPICS, TopicSpec('markers', 'visualization_msgs/msg/MarkerArray')]
    fallback = iter([111, 222])
    source = bag.LogTimeSource(TYPESTORE, topics, lambda: next(fallback))
    assert source.log_time_ns('cmd_vel', _twist(0.0)) == 111  # no stamp seen yet
    assert source.log_time_ns('markers', _markers([])) == 222  # empty: no stamp either
    assert source.log_time_ns('/clock', _clock(5 * DT_NS)) == 5 * DT_NS
    assert source.log_time_ns('cmd_vel', _twist(0.0)) == 5 * DT_NS
    assert source.log_time_ns('tracked_agents', _tracked(7 * DT_NS, 1)) == 7 * DT_NS
    assert source.log_time_ns('tracked_agents', _tracked(6 * DT_NS, 1)) == 6 * DT_NS
    assert source.log_time_ns('cmd_vel', _twist(0.0)) == 7 * DT_NS  # latest, never backwards
    assert source.log_time_ns('markers', _markers([3 * DT_NS, 9 * DT_NS])) == 3 * DT_NS
    assert source.log_time_ns('markers', _markers([])) == 7 * DT_NS
    assert bag.stamp_kind(TYPESTORE, 'geometry_msgs/msg/Twist') is bag.StampKind.NONE
    assert bag.stamp_kind(TYPESTORE, 'nav_msgs/msg/Odometry') is bag.StampKind.LEADING


def test_topic_specs_and_qos() -> None:
    spec = bag.parse_topic_spec('tracked_agents:crowd_msgs/TrackedAgentArray')
    assert spec == TopicSpec('tracked_agents', 'crowd_msgs/msg/TrackedAgentArray')
    assert bag.parse_topic_spec('robot/scan:sensor_msgs/msg/LaserScan').qos is TopicQos.SENSOR
    assert bag.parse_topic_spec(
        'personality/grid:crowd_msgs/msg/PersonalityGrid').qos is TopicQos.LATCHED
    for bad in ('cmd_vel', 'cmd_vel:Twist', ':geometry_msgs/msg/Twist', 'a:b//c'):
        with pytest.raises(BagError, match='topic spec'):
            bag.parse_topic_spec(bad)


def test_writer_rejects_bad_topics(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="'odom'.*nav_msgs/msg/Nope"):
        BagWriter(tmp_path / 'a', [TopicSpec('odom', 'nav_msgs/msg/Nope')], typestore=TYPESTORE)
    with pytest.raises(BagError, match='unique'):
        BagWriter(tmp_path / 'a', [TOPICS[0], TOPICS[0]], typestore=TYPESTORE)
    (tmp_path / 'exists').mkdir()
    with pytest.raises(BagError, match='exists'):
        BagWriter(tmp_path / 'exists', TOPICS, typestore=TYPESTORE)
    with BagWriter(tmp_path / 'b', TOPICS, typestore=TYPESTORE) as writer:
        with pytest.raises(BagError, match="'odom' is not one of"):
            writer.write('odom', 0, b'')


def test_recover_leaves_a_clean_bag_alone(tmp_path: Path) -> None:
    counts = _write_steps(tmp_path / 'run', 10)
    before = (tmp_path / 'run' / 'run.mcap').read_bytes()
    report = recovery.recover_bag(tmp_path / 'run')
    assert report.was_complete and report.dropped_bytes == 0
    assert dict(report.counts) == counts
    assert (tmp_path / 'run' / 'run.mcap').read_bytes() == before


def test_truncated_bag_recovers_a_prefix(tmp_path: Path) -> None:
    # Flushing after every message makes each chunk hold one message, so any cut keeps a
    # prefix of the messages, and nothing after the cut.
    _write_steps(tmp_path / 'full', 40, flush_period_s=1e-9)
    full = (tmp_path / 'full' / 'full.mcap').read_bytes()
    kept: list[int] = []
    for fraction in (0.3, 0.55, 0.8, 0.97):
        cut = tmp_path / f'cut{int(fraction * 100)}'
        shutil.copytree(tmp_path / 'full', cut)
        (cut / 'full.mcap').write_bytes(full[:int(len(full) * fraction)])
        with pytest.raises(BagError, match='crowd_bags.recovery'):
            bag.message_counts(cut)
        report = recovery.recover_bag(cut)
        assert not report.was_complete and report.dropped_bytes > 0
        assert bag.message_counts(cut) == dict(report.counts)
        stamps = [t for topic, t, _ in bag.read_messages(cut, ['/clock'])]
        assert stamps == [k * DT_NS for k in range(len(stamps))]
        assert len(kept) == 0 or len(stamps) >= kept[-1]  # a longer cut keeps more
        kept.append(len(stamps))
        assert report.counts['cmd_vel'] in (len(stamps) - 1, len(stamps))
        meta = yaml.safe_load((cut / 'metadata.yaml').read_text())
        assert meta['rosbag2_bagfile_information']['message_count'] == report.total
        assert not list(tmp_path.glob('.cut*'))  # no temporary directory left behind
    assert 0 < kept[0] < kept[-1] <= 40


WRITER_CHILD = textwrap.dedent('''
    import sys, time
    from crowd_bags import bag
    from crowd_bags.bag import BagWriter, TopicSpec
    ts = bag.make_typestore()
    Time = ts.types['builtin_interfaces/msg/Time']
    with BagWriter(sys.argv[1], [TopicSpec('/clock', 'rosgraph_msgs/msg/Clock')],
                   typestore=ts) as writer:
        for k in range(100000):
            msg = ts.types['rosgraph_msgs/msg/Clock'](clock=Time(sec=k, nanosec=0))
            writer.write('/clock', k * 10**9, bytes(ts.serialize_cdr(msg, 'rosgraph_msgs/msg/Clock')))
            print(k + 1, flush=True)
            time.sleep(0.01)
''')


def test_sigkilled_writer_keeps_all_but_its_last_second(tmp_path: Path) -> None:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    child = subprocess.Popen(
        [sys.executable, '-c', WRITER_CHILD, str(tmp_path / 'run')],
        stdout=subprocess.PIPE, text=True, env=env,
    )
    assert child.stdout is not None
    first_write_s = None
    written = 0
    for line in child.stdout:
        written = int(line)
        first_write_s = first_write_s or time.monotonic()
        if time.monotonic() - first_write_s > 2.5:
            break
    child.send_signal(signal.SIGKILL)
    written = max([written] + [int(line) for line in child.stdout])
    child.wait()
    rate_hz = written / (time.monotonic() - first_write_s)
    report = recovery.recover_bag(tmp_path / 'run')
    kept = report.counts['/clock']
    assert written - 1.5 * rate_hz <= kept <= written, (written, kept, rate_hz)
    stamps = [msg.clock.sec for _, _, msg in bag.read_messages(tmp_path / 'run')]
    assert stamps == list(range(kept))


def test_missing_and_corrupt_bags_give_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(BagError, match='nowhere.*does not exist'):
        bag.message_counts(tmp_path / 'nowhere')
    with pytest.raises(BagError, match='nowhere.*does not exist'):
        recovery.recover_bag(tmp_path / 'nowhere')
    (tmp_path / 'empty').mkdir()
    with pytest.raises(BagError, match='exactly one .mcap'):
        list(bag.read_messages(tmp_path / 'empty'))
    junk = tmp_path / 'junk'
    _write_steps(junk, 3)
    (junk / 'junk.mcap').write_bytes(b'this is not an mcap file at all')
    with pytest.raises(BagError, match='cannot read bag'):
        bag.message_counts(junk)
    with pytest.raises(BagError, match='not an MCAP file'):
        recovery.recover_bag(junk)


def _pymcap_cli() -> str:
    beside = Path(sys.executable).parent / 'pymcap-cli'
    found = str(beside) if beside.exists() else shutil.which('pymcap-cli')
    if found is None:
        pytest.skip('pymcap-cli is not installed')
    return found


def test_pymcap_cli_opens_and_decodes_the_bag(tmp_path: Path) -> None:
    # Every topic gets messages: doctor flags a zero-message channel in the statistics.
    with BagWriter(tmp_path / 'run', TOPICS[:3], typestore=TYPESTORE) as writer:
        for k in range(12):
            writer.write('/clock', k * DT_NS, _clock(k * DT_NS))
            writer.write('tracked_agents', k * DT_NS, _tracked(k * DT_NS, 2))
            writer.write('cmd_vel', k * DT_NS, _twist(0.25))
    mcap_file = str(tmp_path / 'run' / 'run.mcap')
    cli = _pymcap_cli()

    def run(*args: str) -> str:
        done = subprocess.run([cli, *args, mcap_file], capture_output=True, text=True,
                              timeout=60)
        assert done.returncode == 0, done.stdout + done.stderr
        return done.stdout

    info = run('info-json')
    stats = json.loads(info[info.index('{'):])['statistics']
    assert stats['message_count'] == 36 and stats['channel_count'] == 3
    summary = json.loads(run('doctor', '--format', 'jsonl').splitlines()[-1])
    assert summary['errors'] == 0 and summary['warnings'] == 0 and summary['complete']
    line = run('cat', '-t', 'tracked_agents', '-l', '1').splitlines()[0]
    msg = json.loads(line)['message']
    assert [a['track_id'] for a in msg['agents']] == [0, 1]
