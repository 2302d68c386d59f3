"""A session's participant and its session file (``session.yaml`` beside the bag), ROS-free.

The session file holds the participant id, the group label, the self-reported P, E, N (on
the model's PEN scale, as `personality` uses it), the player's track id, who played (a
person at the keys, or a bot and its PEN) and the phases with their times and counters.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

SESSION_FILE = "session.yaml"
BAG_DIR = "bag"
ID_PATTERN = re.compile(r"[A-Za-z0-9_-]{1,64}")
GROUP_PATTERN = re.compile(r"[A-Za-z0-9_-]{0,32}")
PEN_LIMIT = 5.0   # self-reports beyond this are typing errors on the model's scale (its box spans about -2..2)


class SessionError(ValueError):
    """A bad participant entry or session file; the text is one line naming the field."""


@dataclass(frozen=True)
class Participant:
    participant_id: str
    group: str
    self_report: tuple[float, float, float]   # P, E, N

    def as_dict(self) -> dict[str, Any]:
        return {"participant_id": self.participant_id, "group": self.group,
                "self_report": {"p": self.self_report[0], "e": self.self_report[1], "n": self.self_report[2]}}


def parse_participant(form: Any) -> Participant:
    """The participant of the start page's form: participant_id, group, p, e, n."""
    if not isinstance(form, Mapping):
        raise SessionError("start: expected an object with participant_id, group, p, e, n")
    unknown = sorted(set(form) - {"participant_id", "group", "p", "e", "n"})
    if unknown:
        raise SessionError(f"start: unknown field {unknown[0]!r}")
    pid = str(form.get("participant_id", "")).strip()
    if not ID_PATTERN.fullmatch(pid):
        raise SessionError(f"participant_id: 1 to 64 letters, digits, '-' or '_', got {pid!r}")
    group = str(form.get("group", "")).strip()
    if not GROUP_PATTERN.fullmatch(group):
        raise SessionError(f"group: up to 32 letters, digits, '-' or '_', got {group!r}")
    values = []
    for name in ("p", "e", "n"):
        raw = form.get(name)
        try:
            value = float(raw)   # type: ignore[arg-type]
        except (TypeError, ValueError):
            raise SessionError(f"{name}: the self-reported {name.upper()} must be a number, got {raw!r}") from None
        if not (np.isfinite(value) and abs(value) <= PEN_LIMIT):
            raise SessionError(f"{name}: the self-reported {name.upper()} must lie in [-{PEN_LIMIT:g}, {PEN_LIMIT:g}], got {value}")
        values.append(value)
    return Participant(pid, group, (values[0], values[1], values[2]))


def write_session(path: Path, data: Mapping[str, Any]) -> None:
    """Write the session file atomically (a reader never sees half of it)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(yaml.safe_dump(dict(data), sort_keys=False))
    tmp.replace(path)


def read_session(folder: Path) -> dict[str, Any]:
    """The session file of a session folder, checked for what the study needs."""
    path = folder / SESSION_FILE
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise SessionError(f"{path}: cannot read the session file: {err}") from None
    if not isinstance(data, dict):
        raise SessionError(f"{path}: not a session file (no mapping)")
    for key in ("participant_id", "group", "self_report", "player_track_id", "phases"):
        if key not in data:
            raise SessionError(f"{path}: no {key!r}")
    return data
