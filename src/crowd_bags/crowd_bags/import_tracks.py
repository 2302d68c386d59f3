"""Pedestrian-track text files -> a rosbag2 MCAP bag of crowd_msgs/TrackedAgentArray (no robot).

    python -m crowd_bags.import_tracks FILE --out BAG [--format auto|frames|obsmat|csv]
        [--fps F | --frame-step-s S | --data-step-s S] [--step-s S] [--confirm-steps N]
        [--velocities causal|file] [--centre] [--frame-id map] [--start-s 0]

Formats (one annotation per line; blank lines and lines starting with '#' are skipped):
  frames  `frame id x y`, whitespace or tab separated (the common 4-column benchmark layout)
  obsmat  `frame id x z y vx vz vy` (the ETH annotation: y in the 5th column, z and vz unused)
  csv     a header naming the columns: frame (or time, in seconds), id, x, y and optionally
          vx, vy; other names are given with --frame-column, --time-column, --id-column, ...;
          separated by ',', ';', tabs or spaces
`auto` takes csv when the first line is not all numbers, else frames (4 columns) or obsmat (8).

Time: a frame number times the seconds per frame (--frame-step-s, or 1 / --fps). Without
either, the data's own step (the smallest frame difference within a track) is taken to be
--data-step-s seconds (default 0.4, the step of the common benchmark annotations). A CSV time
column is in seconds already. Stamps start at --start-s.

Output: topic `tracked_agents` in --frame-id, one message per instant at which someone is
annotated; with --step-s, one per tick of that step instead, each track's positions
interpolated linearly between its annotations (so a tick sees up to one annotation ahead, as
any resampling between annotations does). Velocities are causal: the backward difference of
the track's positions (0 at a track's first sample), or with --velocities file the file's own
columns (the ETH obsmat's are central differences, which look one annotation ahead). A track
is published from its --confirm-steps-th sample on, as a tracker confirms a new person;
annotations of a track more than 1.5 data steps apart split it, and the part after the gap is
confirmed anew. Ids that are integers in the uint32 range are kept; other ids (or
all, with --renumber-ids) are numbered 0, 1, ... in order of first appearance.
Exit codes: 0 written, 2 bad arguments or input (one line naming the line, column or file).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from crowd_wiring import topics

from .errors import CrowdBagsError
from .track_files import FORMATS, CsvColumns, TrackImportError, TrackRows, read_tracks

TOPIC = topics.TRACKS
MSGTYPE = "crowd_msgs/msg/TrackedAgentArray"
DEFAULT_DATA_STEP_S = 0.4      # the ETH / UCY benchmark annotations: every 0.4 s
GAP_STEPS = 1.5                # annotations further apart than this many data steps are a gap
BODY_RADIUS_M = 0.3            # the workspace's body radius (personality_estimator.units)
UINT32_MAX = 2**32 - 1
PROGRESS_MIN_MESSAGES = 2000   # no bar for short files


@dataclass(frozen=True)
class ImportOptions:
    """How annotations become messages (see the module docstring)."""

    frame_step_s: float | None = None   # seconds per frame-number unit; None: from data_step_s
    data_step_s: float | None = None    # seconds of the data's own step; None: DEFAULT_DATA_STEP_S
    step_s: float | None = None         # resample to this step; None: the file's own instants
    file_velocities: bool = False       # the file's vx, vy instead of the backward difference
    confirm_steps: int = 2              # the first sample has no backward difference yet
    centre: bool = False                # subtract the scene's mean position
    start_s: float = 0.0                # stamp of the first instant
    renumber_ids: bool = False

    def validate(self) -> None:
        for name in ("frame_step_s", "data_step_s", "step_s"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise TrackImportError(f"--{name.replace('_', '-')} must be a positive number, got {value}")
        if self.frame_step_s is not None and self.data_step_s is not None:
            raise TrackImportError("give the seconds per frame (--fps, --frame-step-s) or --data-step-s, not both")
        if self.confirm_steps < 1:
            raise TrackImportError(f"--confirm-steps must be >= 1, got {self.confirm_steps}")
        if not (math.isfinite(self.start_s) and 0 <= self.start_s < 2**31):
            raise TrackImportError(f"--start-s must be in [0, 2^31) s, got {self.start_s}")


@dataclass(frozen=True)
class Scene:
    """The messages of an import: samples row for row, each in message `message`."""

    stamps_ns: np.ndarray        # (K,) int64 stamp of each message, increasing
    message: np.ndarray          # (S,) index into stamps_ns of each published sample, non-decreasing
    ids: np.ndarray              # (S,) int64 track ids in the uint32 range
    positions: np.ndarray        # (S, 2) m
    velocities: np.ndarray       # (S, 2) m/s
    step_s: float                # seconds between the output's samples of a track
    seconds_per_unit: float      # seconds per unit of the file's time column
    data_step_units: float | None   # the data's own step in the file's units (None: no track has two rows)
    in_seconds: bool             # the file's time column was seconds, not frame numbers
    offset: np.ndarray           # (2,) m subtracted from every position
    id_table: dict[str, int] | None  # the file's id -> track id, when renumbered
    num_tracks: int

    def messages(self) -> Iterator[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
        """(stamp ns, ids, positions, velocities) of each message, in stamp order."""
        bounds = np.searchsorted(self.message, np.arange(len(self.stamps_ns) + 1))
        for k, stamp in enumerate(self.stamps_ns.tolist()):
            rows = slice(bounds[k], bounds[k + 1])
            yield stamp, self.ids[rows], self.positions[rows], self.velocities[rows]


# ---- conversion ----------------------------------------------------------------------------

def map_ids(raw: np.ndarray, renumber: bool = False) -> tuple[np.ndarray, dict[str, int] | None]:
    """Track ids (R,) for the file's ids: kept when all are distinct integers in the uint32 range,
    else 0, 1, ... in order of first appearance (then also the table file id -> track id)."""
    unique, first, inverse = np.unique(raw, return_index=True, return_inverse=True)
    if not renumber:
        try:
            numeric = unique.astype(float)
        except ValueError:
            numeric = None
        if (numeric is not None and np.all(numeric == np.round(numeric)) and np.all(numeric >= 0)
                and np.all(numeric <= UINT32_MAX) and len(np.unique(numeric)) == len(unique)):
            return numeric.astype(np.int64)[inverse], None
    number = np.empty(len(unique), dtype=np.int64)
    number[np.argsort(first)] = np.arange(len(unique))
    return number[inverse], {_id_text(unique[k]): int(number[k]) for k in np.argsort(first)}


def _id_text(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float | np.floating) else str(value)


def data_step(times: np.ndarray, ids: np.ndarray) -> float | None:
    """The smallest time difference between two annotations of one track (None: no track has two)."""
    order = np.lexsort((times, ids))
    same = ids[order][1:] == ids[order][:-1]
    steps = np.diff(times[order])[same]
    steps = steps[steps > 0]
    return float(steps.min()) if len(steps) else None


def _check_duplicates(rows: TrackRows, ids: np.ndarray, order: np.ndarray) -> None:
    same = (ids[order][1:] == ids[order][:-1]) & (rows.times[order][1:] == rows.times[order][:-1])
    if same.any():
        k = int(np.flatnonzero(same)[0])
        a, b = rows.lines[order[k]], rows.lines[order[k + 1]]
        raise TrackImportError(f"lines {min(a, b)} and {max(a, b)}: track {_id_text(rows.ids[order[k]])} "
                               f"twice at {'time' if rows.in_seconds else 'frame'} {rows.times[order[k]]:g}")


def _seconds_per_unit(rows: TrackRows, options: ImportOptions, step_units: float | None) -> float:
    if rows.in_seconds:
        if options.frame_step_s is not None or options.data_step_s is not None:
            raise TrackImportError("the CSV's time column is in seconds: --fps, --frame-step-s and "
                                   "--data-step-s apply to frame numbers")
        return 1.0
    if options.frame_step_s is not None:
        return options.frame_step_s
    if step_units is None:
        raise TrackImportError("cannot detect the data's step (no track has two annotations); "
                               "give --fps or --frame-step-s")
    return (options.data_step_s or DEFAULT_DATA_STEP_S) / step_units


def _interpolate(knots: np.ndarray, values: np.ndarray, at: np.ndarray, tolerance: float) -> np.ndarray:
    """`values` (n, 2) at `knots` (n,), linearly at `at` (inside the knots); exact on a knot."""
    below = np.clip(np.searchsorted(knots, at, side="right") - 1, 0, len(knots) - 1)
    above = np.minimum(below + 1, len(knots) - 1)
    span = knots[above] - knots[below]
    weight = np.where(span > 0, (at - knots[below]) / np.where(span > 0, span, 1.0), 0.0)[:, None]
    out = values[below] + weight * (values[above] - values[below])
    out = np.where((np.abs(at - knots[below]) <= tolerance)[:, None], values[below], out)
    return np.where((np.abs(at - knots[above]) <= tolerance)[:, None], values[above], out)


def _backward_velocities(positions: np.ndarray, times_s: np.ndarray) -> np.ndarray:
    """(p_j - p_{j-1}) / (t_j - t_{j-1}) of one track part, 0 at its first sample (nothing before it)."""
    velocities = np.zeros_like(positions)
    velocities[1:] = np.diff(positions, axis=0) / np.diff(times_s)[:, None]
    return velocities


def convert(rows: TrackRows, options: ImportOptions = ImportOptions()) -> Scene:
    """The messages of `rows` under `options` (pure: no ROS, no files)."""
    options.validate()
    if options.file_velocities and rows.velocities is None:
        raise TrackImportError("--velocities file: this file has no velocity columns")
    ids, id_table = map_ids(rows.ids, options.renumber_ids)
    order = np.lexsort((rows.times, ids))
    _check_duplicates(rows, ids, order)
    step_units = data_step(rows.times, ids)
    per_unit = _seconds_per_unit(rows, options, step_units)
    offset = rows.positions.mean(axis=0) if options.centre else np.zeros(2)
    units = rows.times - rows.times.min()            # exact for integer frame numbers
    resample_units = None if options.step_s is None else options.step_s / per_unit
    tolerance = 1e-9 * (resample_units or step_units or 1.0)
    gap_units = GAP_STEPS * step_units if step_units is not None else math.inf
    # A new part starts at every track change and every gap.
    sorted_ids, sorted_units = ids[order], units[order]
    starts = np.flatnonzero(np.r_[True, (sorted_ids[1:] != sorted_ids[:-1])
                                  | (np.diff(sorted_units) > gap_units + tolerance)])
    instants, sample_at, sample_ids, sample_positions, sample_velocities = [], [], [], [], []
    for part in np.split(order, starts[1:]):
        knots = units[part]
        positions = rows.positions[part]
        given = rows.velocities[part] if options.file_velocities and rows.velocities is not None else None
        if resample_units is None:
            at, times_s = knots, knots * per_unit
        else:
            ticks = np.arange(math.ceil((knots[0] - tolerance) / resample_units),
                              math.floor((knots[-1] + tolerance) / resample_units) + 1)
            at, times_s = ticks.astype(float), ticks * options.step_s
            positions = _interpolate(knots, positions, ticks * resample_units, tolerance)
            given = None if given is None else _interpolate(knots, given, ticks * resample_units, tolerance)
        velocities = given if given is not None else _backward_velocities(positions, times_s)
        keep = slice(options.confirm_steps - 1, None)
        instants.append(at)
        sample_at.append(at[keep])
        sample_ids.append(np.full(len(at[keep]), ids[part[0]]))
        # Centred after differencing, so that centring leaves the velocities as they are, to the bit.
        sample_positions.append(positions[keep] - offset)
        sample_velocities.append(velocities[keep])
    instant_keys = np.unique(np.concatenate(instants))   # every instant someone is seen, confirmed or not
    message = np.searchsorted(instant_keys, np.concatenate(sample_at))
    published_ids = np.concatenate(sample_ids)
    by_message = np.lexsort((published_ids, message))
    start_ns = round(options.start_s * 1e9)
    seconds = instant_keys * (per_unit if resample_units is None else options.step_s)
    return Scene(
        stamps_ns=start_ns + np.round(seconds * 1e9).astype(np.int64),
        message=message[by_message], ids=published_ids[by_message],
        positions=np.concatenate(sample_positions)[by_message],
        velocities=np.concatenate(sample_velocities)[by_message],
        step_s=options.step_s or (step_units or 0.0) * per_unit, seconds_per_unit=per_unit,
        data_step_units=step_units, in_seconds=rows.in_seconds, offset=offset, id_table=id_table,
        num_tracks=len(np.unique(ids)))


# ---- bag -----------------------------------------------------------------------------------

class _Messages:
    """TrackedAgentArray payloads (CDR) from the bag's typestore: no rclpy needed."""

    def __init__(self, typestore: Any, frame_id: str) -> None:
        self.typestore = typestore
        self.types = typestore.types
        self.frame_id = frame_id

    def serialize(self, stamp_ns: int, ids: np.ndarray, positions: np.ndarray, velocities: np.ndarray) -> bytes:
        t = self.types
        agents = []
        for key, (x, y), (vx, vy) in zip(ids.tolist(), positions.tolist(), velocities.tolist()):
            # A tracker's orientation is the facing direction: here the causal velocity's, if any.
            yaw = math.atan2(vy, vx) if (vx or vy) else 0.0
            pose = t["geometry_msgs/msg/Pose"](
                position=t["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
                orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)))
            twist = t["geometry_msgs/msg/Twist"](linear=t["geometry_msgs/msg/Vector3"](x=vx, y=vy, z=0.0),
                                                 angular=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0))
            agents.append(t["crowd_msgs/msg/TrackedAgent"](
                track_id=key,
                pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
                twist=t["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
                radius_m=BODY_RADIUS_M))
        stamp = t["builtin_interfaces/msg/Time"](sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)
        msg = t[MSGTYPE](header=t["std_msgs/msg/Header"](stamp=stamp, frame_id=self.frame_id), agents=agents)
        return bytes(self.typestore.serialize_cdr(msg, MSGTYPE))


def write_bag(scene: Scene, out: Path, frame_id: str = "map", progress: bool = True) -> int:
    """Write `scene` as a new bag at `out`; returns the messages written."""
    from . import bag  # the bag writer needs rosbags and the message definitions, the conversion does not

    out.parent.mkdir(parents=True, exist_ok=True)
    typestore = bag.make_typestore()
    messages = _Messages(typestore, frame_id)
    total = len(scene.stamps_ns)
    with bag.BagWriter(out, [bag.TopicSpec(TOPIC, MSGTYPE)], typestore=typestore) as writer, \
            tqdm(total=total, desc="import", unit="msg", disable=not progress or total < PROGRESS_MIN_MESSAGES) as bar:
        for stamp_ns, ids, positions, velocities in scene.messages():
            writer.write(TOPIC, stamp_ns, messages.serialize(stamp_ns, ids, positions, velocities))
            bar.update(1)
    return total


def import_tracks(path: Path, out: Path, fmt: str = "auto", columns: CsvColumns = CsvColumns(),
                  options: ImportOptions = ImportOptions(), frame_id: str = "map", progress: bool = True) -> Scene:
    """Read `path`, convert it and write the bag `out`; returns the scene written."""
    if out.exists():
        raise TrackImportError(f"--out {out} exists already")
    scene = convert(read_tracks(path, fmt, columns), options)
    write_bag(scene, out, frame_id, progress)
    return scene


def _describe_time(scene: Scene, options: ImportOptions) -> str:
    if scene.in_seconds:
        return "time column in seconds"
    if scene.data_step_units is None:
        return f"{scene.seconds_per_unit:g} s per frame"
    how = "given" if options.frame_step_s is not None else f"data step taken as {options.data_step_s or DEFAULT_DATA_STEP_S:g} s"
    return f"frames {scene.data_step_units:g} apart = {scene.data_step_units * scene.seconds_per_unit:g} s ({how})"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="import_tracks", description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="\n".join(__doc__.splitlines()[5:]))
    parser.add_argument("input", type=Path, help="track file (frames, obsmat or CSV)")
    parser.add_argument("--out", type=Path, required=True, help="new bag directory to write (must not exist)")
    parser.add_argument("--format", choices=FORMATS, default="auto")
    timing = parser.add_mutually_exclusive_group()
    timing.add_argument("--fps", type=float, help="frame numbers per second")
    timing.add_argument("--frame-step-s", type=float, help="seconds per frame-number unit")
    timing.add_argument("--data-step-s", type=float,
                        help=f"seconds of the data's own step, the smallest frame difference of a track "
                             f"(default {DEFAULT_DATA_STEP_S})")
    parser.add_argument("--step-s", type=float, help="resample every track to this step (s); default: the file's instants")
    parser.add_argument("--velocities", choices=("causal", "file"), default="causal",
                        help="causal: backward difference of the positions; file: the file's vx, vy columns "
                             "(the ETH obsmat's look one annotation ahead)")
    parser.add_argument("--confirm-steps", type=int, default=2, help="publish a track from its N-th sample on")
    parser.add_argument("--centre", action="store_true", help="subtract the scene's mean position")
    parser.add_argument("--frame-id", default="map")
    parser.add_argument("--start-s", type=float, default=0.0, help="stamp of the first instant (s)")
    parser.add_argument("--renumber-ids", action="store_true", help="number the tracks 0, 1, ... even when the ids fit")
    parser.add_argument("--id-map", type=Path, help="write the file's id -> track id table here (CSV) when renumbered")
    for field in fields(CsvColumns):
        parser.add_argument(f"--{field.name}-column", metavar="NAME", help=f"CSV header name of the {field.name} column")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    frame_step_s = args.frame_step_s if args.fps is None else 1.0 / args.fps if args.fps > 0 else math.nan
    options = ImportOptions(frame_step_s=frame_step_s,
                            data_step_s=args.data_step_s, step_s=args.step_s,
                            file_velocities=args.velocities == "file", confirm_steps=args.confirm_steps,
                            centre=args.centre, start_s=args.start_s, renumber_ids=args.renumber_ids)
    columns = CsvColumns(**{f.name: getattr(args, f"{f.name}_column") for f in fields(CsvColumns)})
    try:
        if args.fps is not None and not args.fps > 0:
            raise TrackImportError(f"--fps must be a positive number, got {args.fps}")
        scene = import_tracks(args.input, args.out, args.format, columns, options, args.frame_id,
                              progress=not args.no_progress)
        if args.id_map is not None and scene.id_table is not None:
            args.id_map.write_text("file_id,track_id\n" + "".join(f"{k},{v}\n" for k, v in scene.id_table.items()))
    except (CrowdBagsError, OSError) as err:
        print(f"import_tracks: {err}", file=sys.stderr)
        return 2
    notes = [_describe_time(scene, options),
             f"each track published from its sample {options.confirm_steps} on"]
    if scene.id_table is not None:
        notes.append("ids renumbered" + (f" (table in {args.id_map})" if args.id_map else ""))
    if options.centre:
        notes.append(f"centred by ({-scene.offset[0]:+.3f}, {-scene.offset[1]:+.3f}) m")
    print(f"import_tracks: wrote {args.out}: {scene.num_tracks} people, {len(scene.ids)} samples in {len(scene.stamps_ns)} "
          f"messages every {scene.step_s:g} s on {TOPIC} in {args.frame_id}; " + ", ".join(notes))
    return 0


if __name__ == "__main__":
    sys.exit(main())
