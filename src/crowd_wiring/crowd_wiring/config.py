"""The one way configs are declared: frozen dataclasses whose fields carry their own description.

Pure modules define `@dataclass(frozen=True)` configs with `param(default, "description")`
fields; nodes turn each field into a same-named ROS parameter (see `ros_params.py`), and YAML
files set them by the same names.
"""

from __future__ import annotations

import dataclasses
import difflib
from typing import Any, Iterable, Mapping, TypeVar

T = TypeVar("T")


def param(default: Any, description: str) -> Any:
    """A dataclass field with a default and a one-line description (unit included)."""
    return dataclasses.field(default=default, metadata={"description": description})


def describe(config_type: type) -> dict[str, str]:
    """Field name -> description for a config dataclass."""
    return {f.name: f.metadata.get("description", "") for f in dataclasses.fields(config_type)}


def parameter_defaults(*config_types: type) -> dict[str, Any]:
    """Parameter name -> default over the fields of config dataclasses (a node's parameters)."""
    return {f.name: f.default for config_type in config_types for f in dataclasses.fields(config_type)}


def unknown_parameter(name: str, known: Iterable[str], owner: str) -> str:
    """One line naming an unknown parameter and the closest known name (a misspelling runs on defaults)."""
    known = sorted(known)
    close = difflib.get_close_matches(name, known, n=1, cutoff=0.6)
    hint = f"did you mean {close[0]!r}?" if close else f"known: {', '.join(known)}"
    return f"{name}: unknown parameter of {owner}; {hint}"


def replace_checked(config: T, values: Mapping[str, Any]) -> T:
    """`config` with `values` applied; unknown names and wrong types raise ValueError naming them."""
    known = {f.name: f for f in dataclasses.fields(config)}  # type: ignore[arg-type]
    converted: dict[str, Any] = {}
    for name, value in values.items():
        if name not in known:
            raise ValueError(unknown_parameter(name, known, type(config).__name__))
        default = getattr(config, name)
        if isinstance(default, bool) or isinstance(value, bool):
            if not isinstance(value, bool) or not isinstance(default, bool):
                raise ValueError(f"{name}: expected {type(default).__name__}, got {value!r}")
        elif isinstance(default, float) and isinstance(value, int):
            value = float(value)
        elif isinstance(default, (list, tuple)):
            value = type(default)(value)
        if not isinstance(value, type(default)):
            raise ValueError(f"{name}: expected {type(default).__name__}, got {value!r}")
        converted[name] = value
    return dataclasses.replace(config, **converted)  # type: ignore[type-var]
