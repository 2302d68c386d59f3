"""The workspace toolchain: Jazzy wheels, the built crowd_msgs, and a real symlink install."""

from __future__ import annotations

import glob
import importlib
import importlib.metadata
import os
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
MSG_DIR = ROOT / "src" / "crowd_msgs" / "msg"
INSTALL = ROOT / "install"
PYTHON_PACKAGES = ("crowd_wiring", "crowd_bags", "personality_estimator", "crowd_sim_node", "active_planner",
                   "crowd_adapters", "crowd_tools")

pytestmark = pytest.mark.ros

# Outside the workspace environment (plain pytest, no tools/env.sh) there is nothing to check;
# inside it, a missing or broken build must fail, not skip.
if str(INSTALL / "crowd_msgs") not in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
    pytest.skip("workspace not sourced (run make test)", allow_module_level=True)

from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from rosidl_parser.definition import (  # noqa: E402
    AbstractGenericString,
    AbstractSequence,
    Array,
    BasicType,
    NamespacedType,
)

MESSAGE_NAMES = sorted(path.stem for path in MSG_DIR.glob("*.msg"))


def _sample_value(slot_type: Any) -> Any:
    """A non-default value for one field, so that a round trip shows every field survives."""
    if isinstance(slot_type, BasicType):
        name = slot_type.typename
        if name == "boolean":
            return True
        if name in ("float", "double"):
            return 1.5  # exact in float32 too
        if name == "octet":
            return b"\x07"
        if name == "char":
            return "c"
        return 7
    if isinstance(slot_type, AbstractGenericString):
        return "crowd"
    if isinstance(slot_type, NamespacedType):
        module = importlib.import_module(".".join(slot_type.namespaces))
        return _filled(getattr(module, slot_type.name))
    if isinstance(slot_type, Array):
        return [_sample_value(slot_type.value_type)] * slot_type.size
    if isinstance(slot_type, AbstractSequence):
        return [_sample_value(slot_type.value_type)] * 2
    raise TypeError(f"no sample value for field type {slot_type!r}")


def _filled(message_class: type) -> Any:
    message = message_class()
    fields = message.get_fields_and_field_types()
    for field, slot_type in zip(fields, message.SLOT_TYPES, strict=True):
        setattr(message, field, _sample_value(slot_type))
    return message


def test_every_msg_file_is_built() -> None:
    assert MESSAGE_NAMES, f"no .msg files under {MSG_DIR}"
    module = importlib.import_module("crowd_msgs.msg")
    assert Path(module.__file__).resolve().is_relative_to(ROOT), module.__file__
    missing = [name for name in MESSAGE_NAMES if not hasattr(module, name)]
    assert not missing, f"crowd_msgs.msg lacks {missing}: rebuild with make setup"


@pytest.mark.parametrize("name", MESSAGE_NAMES)
def test_message_round_trips_through_cdr(name: str) -> None:
    message_class = getattr(importlib.import_module("crowd_msgs.msg"), name)
    for message in (message_class(), _filled(message_class)):
        data = serialize_message(message)
        assert isinstance(data, bytes) and data
        assert deserialize_message(data, message_class) == message


def test_rclpy_is_jazzy() -> None:
    assert importlib.metadata.version("ros-rclpy").startswith("7.1.")
    import rclpy

    assert Path(rclpy.__file__).resolve().is_relative_to((ROOT / ".venv").resolve())  # .venv may be a link


def test_rmw_is_fastrtps() -> None:
    from rclpy.utilities import get_rmw_implementation_identifier

    assert get_rmw_implementation_identifier() == "rmw_fastrtps_cpp"


def test_setuptools_keeps_symlink_install() -> None:
    major = int(importlib.metadata.version("setuptools").split(".")[0])
    assert major < 80, "setuptools >= 80 turns colcon's --symlink-install into a copy"


@pytest.mark.parametrize("package", PYTHON_PACKAGES)
def test_python_package_is_symlinked_to_src(package: str) -> None:
    site_packages = INSTALL / package / "lib" / "python3.*" / "site-packages"
    egg_links = glob.glob(str(site_packages / "*.egg-link"))
    assert len(egg_links) == 1, f"{package} is not a develop (symlink) install: {egg_links}"
    build_dir = Path(Path(egg_links[0]).read_text(encoding="utf-8").splitlines()[0])
    module_dir = build_dir / package
    assert module_dir.is_symlink(), f"{module_dir} is a copy, not a link into src/"
    assert module_dir.resolve() == (ROOT / "src" / package / package).resolve()
    assert (module_dir / "__init__.py").is_file()


def test_rosidl_cmake_exports_name_this_python() -> None:
    pattern = ROOT / ".venv" / "share" / "*" / "cmake" / "*rosidl_generator_pyExport.cmake"
    exports = glob.glob(str(pattern))
    assert exports
    stale = [path for path in exports if "/opt/python/" in Path(path).read_text(encoding="utf-8")]
    assert not stale, f"setup's fix-up missed {stale}"
