"""Pedestrian-track text files read row for row (import_tracks.py turns them into a bag).

Formats (one annotation per line; blank lines and lines starting with '#' are skipped):
  frames  `frame id x y`, whitespace or tab separated (the common 4-column benchmark layout)
  obsmat  `frame id x z y vx vz vy` (the ETH annotation: y in the 5th column, z and vz unused)
  csv     a header naming the columns: frame (or time, in seconds), id, x, y and optionally
          vx, vy; other names are given by CsvColumns; separated by ',', ';', tabs or spaces
`auto` takes csv when the first line is not all numbers, else frames (4 columns) or obsmat (8).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from .errors import CrowdBagsError

FORMATS = ("auto", "frames", "obsmat", "csv")
FORMAT_COLUMNS = {"frames": ("frame", "id", "x", "y"), "obsmat": ("frame", "id", "x", "z", "y", "vx", "vz", "vy")}
COLUMN_ALIASES = {
    "frame": ("frame", "frame_number", "frame_no"),
    "time": ("time", "t", "time_s", "timestamp"),
    "id": ("id", "track_id", "agent_id", "ped_id", "person_id", "pedestrian_id"),
    "x": ("x", "pos_x", "x_m"),
    "y": ("y", "pos_y", "y_m"),
    "vx": ("vx", "vel_x", "vx_mps"),
    "vy": ("vy", "vel_y", "vy_mps"),
}


class TrackImportError(CrowdBagsError):
    """A track file that cannot be imported; the message names the file, line or column."""


@dataclass(frozen=True)
class TrackRows:
    """The annotations of a file, row for row, as read."""

    times: np.ndarray               # (R,) frame numbers, or seconds when `in_seconds`
    ids: np.ndarray                 # (R,) the file's ids (numbers, or strings from a CSV)
    positions: np.ndarray           # (R, 2) m
    velocities: np.ndarray | None   # (R, 2) m/s, the file's own; None when it has none
    lines: np.ndarray               # (R,) 1-based line numbers, for error messages
    in_seconds: bool = False


@dataclass(frozen=True)
class CsvColumns:
    """Header names of a CSV's columns; None = found by the usual names (COLUMN_ALIASES)."""

    frame: str | None = None
    time: str | None = None
    id: str | None = None
    x: str | None = None
    y: str | None = None
    vx: str | None = None
    vy: str | None = None


def _data_lines(lines: Sequence[str]) -> Iterator[tuple[int, str]]:
    for number, line in enumerate(lines, 1):
        text = line.strip()
        if text and not text.startswith("#"):
            yield number, text


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _numbers(number: int, fields_: Sequence[str], text: str) -> list[float]:
    try:
        values = [float(f) for f in fields_]
    except ValueError:
        raise TrackImportError(f"line {number}: not a number in {text[:80]!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise TrackImportError(f"line {number}: NaN or inf in {text[:80]!r}")
    return values


def detect_format(lines: Sequence[str]) -> str:
    """'csv' when the first data line is not all numbers, else 'frames' (4 columns) or 'obsmat' (8)."""
    first = next(_data_lines(lines), None)
    if first is None:
        raise TrackImportError("no track rows (the file is empty or only comments)")
    number, text = first
    fields_ = text.split()
    if not all(_is_number(f) for f in fields_):
        return "csv"
    by_count = {len(columns): name for name, columns in FORMAT_COLUMNS.items()}
    if len(fields_) not in by_count:
        raise TrackImportError(f"line {number}: cannot tell the format from {len(fields_)} numeric columns "
                               f"(frames has 4, obsmat 8); give --format")
    return by_count[len(fields_)]


def parse_columns(lines: Sequence[str], fmt: str) -> TrackRows:
    """Rows of a whitespace-separated 'frames' or 'obsmat' file."""
    columns = FORMAT_COLUMNS[fmt]
    values, numbers = [], []
    for number, text in _data_lines(lines):
        fields_ = text.split()
        if len(fields_) != len(columns):
            raise TrackImportError(f"line {number}: expected {len(columns)} columns ({' '.join(columns)}), "
                                   f"got {len(fields_)}: {text[:80]!r}")
        values.append(_numbers(number, fields_, text))
        numbers.append(number)
    if not values:
        raise TrackImportError("no track rows (the file is empty or only comments)")
    table = np.array(values, dtype=float)
    at = {name: k for k, name in enumerate(columns)}
    velocities = table[:, [at["vx"], at["vy"]]] if "vx" in at else None
    return TrackRows(table[:, at["frame"]], table[:, at["id"]], table[:, [at["x"], at["y"]]], velocities,
                     np.array(numbers))


def _split_csv(text: str, delimiter: str | None) -> list[str]:
    if delimiter is None:
        return text.split()
    return [f.strip() for f in next(csv.reader([text], delimiter=delimiter))]


def _resolve_columns(header: list[str], columns: CsvColumns) -> dict[str, int]:
    """Field name -> column index; raises for a named column the header lacks or a missing one."""
    lower = [h.lower() for h in header]
    found: dict[str, int] = {}
    for field in fields(CsvColumns):
        name = getattr(columns, field.name)
        if name is not None:
            if name not in header:
                raise TrackImportError(f"unknown column {name!r} (--{field.name}-column); "
                                       f"the header has: {', '.join(header)}")
            found[field.name] = header.index(name)
        else:
            match = next((lower.index(a) for a in COLUMN_ALIASES[field.name] if a in lower), None)
            if match is not None:
                found[field.name] = match
    if columns.frame is not None and columns.time is not None:
        raise TrackImportError("give --frame-column or --time-column, not both")
    # Seconds need no assumed frame rate: a time column wins unless a frame column is named.
    found.pop("frame" if "time" in found and columns.frame is None else "time", None)
    for name in ("frame", "id", "x", "y") if "time" not in found else ("id", "x", "y"):
        if name not in found:
            what = "frame or time" if name == "frame" else name
            raise TrackImportError(f"no {what} column: the header has {', '.join(header)}; "
                                   f"name it with --{name}-column")
    if ("vx" in found) != ("vy" in found):
        raise TrackImportError(f"the header has {'vx' if 'vx' in found else 'vy'} but not the other velocity column")
    return found


def parse_csv(lines: Sequence[str], columns: CsvColumns = CsvColumns()) -> TrackRows:
    """Rows of a CSV with a header (see CsvColumns); ids are kept as the strings they are."""
    data = _data_lines(lines)
    first = next(data, None)
    if first is None:
        raise TrackImportError("no track rows (the file is empty or only comments)")
    header_line, header_text = first
    delimiter = next((d for d in (",", ";", "\t") if d in header_text), None)
    header = _split_csv(header_text, delimiter)
    if all(_is_number(h) for h in header):
        raise TrackImportError(f"line {header_line}: a CSV needs a header naming its columns, got numbers")
    at = _resolve_columns(header, columns)
    time_key = "time" if "time" in at else "frame"
    value_keys = [time_key, "x", "y"] + (["vx", "vy"] if "vx" in at else [])
    values, ids, numbers = [], [], []
    for number, text in data:
        fields_ = _split_csv(text, delimiter)
        if len(fields_) != len(header):
            raise TrackImportError(f"line {number}: expected {len(header)} columns like the header, "
                                   f"got {len(fields_)}: {text[:80]!r}")
        values.append(_numbers(number, [fields_[at[k]] for k in value_keys], text))
        ids.append(fields_[at["id"]])
        numbers.append(number)
    if not values:
        raise TrackImportError("no track rows below the header")
    table = np.array(values, dtype=float)
    return TrackRows(table[:, 0], np.array(ids, dtype=str), table[:, 1:3], table[:, 3:5] if "vx" in at else None,
                     np.array(numbers), in_seconds=time_key == "time")


def read_tracks(path: Path, fmt: str = "auto", columns: CsvColumns = CsvColumns()) -> TrackRows:
    """The rows of a track file; errors name the file."""
    try:
        lines = path.read_text(encoding="utf-8-sig").splitlines()
    except (OSError, UnicodeDecodeError) as err:
        raise TrackImportError(f"cannot read {path}: {err}") from err
    try:
        fmt = detect_format(lines) if fmt == "auto" else fmt
        if fmt == "csv":
            return parse_csv(lines, columns)
        if fmt not in FORMAT_COLUMNS:
            raise TrackImportError(f"unknown format {fmt!r}; one of {', '.join(FORMATS)}")
        return parse_columns(lines, fmt)
    except TrackImportError as err:
        raise TrackImportError(f"{path}: {err}") from None
