"""Declare a config dataclass as ROS parameters (with descriptions) and read it back."""

from __future__ import annotations

import dataclasses
from typing import TypeVar

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.node import Node

from .config import describe, replace_checked, unknown_parameter

T = TypeVar("T")


def declare_config(node: Node, default: T, read_only: bool = True) -> T:
    """Declare one ROS parameter per field of `default` and return the config the node was given.

    Raises ValueError naming the parameter when a value has the wrong type; the config's
    own `validate()` (when it has one) runs on the result.
    """
    descriptions = describe(type(default))
    values = {}
    for f in dataclasses.fields(default):  # type: ignore[arg-type]
        value = getattr(default, f.name)
        declared = list(value) if isinstance(value, tuple) else value
        descriptor = ParameterDescriptor(description=descriptions[f.name], read_only=read_only)
        try:
            values[f.name] = node.declare_parameter(f.name, declared, descriptor).value
        except ParameterException as err:  # e.g. a string given for an integer
            raise ValueError(f"{f.name}: {' '.join(str(err).split())}") from err
    config = replace_checked(default, values)
    validate = getattr(config, "validate", None)
    if callable(validate):
        validate()
    return config


def refuse_unknown_parameters(node: Node) -> None:
    """Raise ValueError for a parameter given to `node` (command line, parameters file) that it
    never declared, naming the closest declared one. Call it after the last declaration."""
    declared = set(node.list_parameters([], 0).names)
    # rclpy keeps undeclared overrides without a word; they are only reachable here.
    given = sorted(set(node._parameter_overrides) - declared)
    if given:
        raise ValueError(unknown_parameter(given[0], declared, node.get_name()))
