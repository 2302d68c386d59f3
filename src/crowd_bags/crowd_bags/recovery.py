"""Closing a bag whose recorder was killed: every complete message that reached the disk is
copied into a new, indexed MCAP and metadata.yaml is rewritten with the true counts.

    python -m crowd_bags.recovery BAG...
"""

from __future__ import annotations

import os
import struct
import sys
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from rosbags.interfaces import Qos
from rosbags.rosbag2 import ReaderError, StoragePlugin, Writer
from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from .bag import ROSBAG2_VERSION, BagError, mcap_file, message_counts


@dataclass(frozen=True)
class RecoveryReport:
    """What ``recover_bag`` found and kept."""

    path: Path
    was_complete: bool  # the bag was closed cleanly; nothing was rewritten
    counts: Mapping[str, int]  # messages per topic in the bag now
    dropped_bytes: int  # bytes of the unreadable tail that were discarded

    @property
    def total(self) -> int:
        """Messages in the bag now."""
        return sum(self.counts.values())


def _qos_of(channel: Channel) -> list[Qos]:
    text = channel.metadata.get('offered_qos_profiles', '')
    try:
        return parse_qos(text)
    except (ReaderError, KeyError, TypeError):
        return []


def _copy_records(mcap_path: Path, writer: Writer) -> tuple[dict[str, int], int]:
    """Copy every complete message of a possibly truncated MCAP into ``writer``.

    Returns the messages per topic and the size of the unreadable tail that was dropped.
    """
    schemas: dict[int, Schema] = {}
    conns = {}
    counts: dict[str, int] = {}
    good_end = 0
    with mcap_path.open('rb') as stream:
        try:
            # Channels precede their messages in MCAP, so one pass suffices; the summary
            # section repeats schemas and channels.
            for record in StreamReader(stream).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif (isinstance(record, Channel) and record.schema_id in schemas
                      and record.id not in conns):
                    schema = schemas[record.schema_id]
                    msgdef = schema.data.decode()
                    typestore = get_typestore(Stores.EMPTY)
                    typestore.register(get_types_from_msg(msgdef, schema.name))
                    conns[record.id] = writer.add_connection(
                        record.topic, schema.name, msgdef=msgdef,
                        rihs01=typestore.hash_rihs01(schema.name),
                        serialization_format=record.message_encoding,
                        offered_qos_profiles=_qos_of(record),
                    )
                    counts[record.topic] = 0
                elif isinstance(record, Message) and record.channel_id in conns:
                    conn = conns[record.channel_id]
                    writer.write(conn, record.log_time, record.data)
                    counts[conn.topic] += 1
                good_end = stream.tell()
        except McapError as err:
            if good_end == 0:
                msg = f'{mcap_path} is not an MCAP file: {err}'
                raise BagError(msg) from err
        except (struct.error, ValueError):
            pass  # a record cut off by the kill: everything before it is kept
    return counts, mcap_path.stat().st_size - good_end


def recover_bag(path: Path | str) -> RecoveryReport:
    """Make the bag at ``path`` complete and indexed, keeping every message that reached the
    disk, and rewrite metadata.yaml with the true counts. A clean bag is left as it is."""
    path = Path(path)
    mcap_path = mcap_file(path)
    try:
        return RecoveryReport(path, True, message_counts(path), 0)
    except BagError:
        pass
    with tempfile.TemporaryDirectory(dir=path.parent, prefix=f'.{path.name}.recover-') as tmp:
        # rosbags names the file after its directory: build under the same name.
        new_path = Path(tmp) / path.name
        writer = Writer(new_path, version=ROSBAG2_VERSION, storage_plugin=StoragePlugin.MCAP)
        writer.open()
        try:
            counts, dropped = _copy_records(mcap_path, writer)
        finally:
            writer.close()
        new_mcap = new_path / f'{path.name}.mcap'
        os.replace(new_mcap, path / new_mcap.name)
        if mcap_path.name != new_mcap.name:
            mcap_path.unlink()
        os.replace(new_path / 'metadata.yaml', path / 'metadata.yaml')
    return RecoveryReport(path, False, counts, dropped)


def main(argv: Sequence[str] | None = None) -> int:
    """`python -m crowd_bags.recovery BAG...`: close bags whose recorder died (and whose
    orchestrator could not recover them), keeping every message that reached the disk."""
    import argparse

    parser = argparse.ArgumentParser(prog='python -m crowd_bags.recovery', description=(main.__doc__ or '').split('\n')[0])
    parser.add_argument('bags', type=Path, nargs='+', help='rosbag2 directories to make complete and indexed')
    args = parser.parse_args(argv)
    code = 0
    for path in args.bags:
        try:
            report = recover_bag(path)
        except BagError as err:
            print(f'{path}: {err}', file=sys.stderr)
            code = 2
            continue
        state = ('already complete' if report.was_complete else
                 f'recovered, dropped the last {report.dropped_bytes} bytes')
        print(f'{path}: {state}; {report.total} messages')
    return code


if __name__ == '__main__':
    sys.exit(main())
