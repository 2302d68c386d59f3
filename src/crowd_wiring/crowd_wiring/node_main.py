"""The one `main()` of every node: Jazzy's init / spin / shutdown idiom, with clear start errors."""

from __future__ import annotations

import sys
from typing import Callable, NoReturn, TypeVar

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.utilities import try_shutdown

N = TypeVar("N", bound=Node)
CONFIG_ERROR_EXIT = 2


def run_node(make_node: Callable[[], N], name: str, *, fatal: tuple[type[BaseException], ...] = (ValueError,),
             spin: Callable[[N], None] = rclpy.spin, on_exit: Callable[[N], None] | None = None,
             args: list[str] | None = None) -> NoReturn:
    """Create the node, spin it until shutdown or SIGINT, clean up, exit.

    An exception of a `fatal` type while the node starts or runs (a bad parameter, a missing
    model file) is printed as one line naming the node, and the process exits with 2.
    `on_exit` runs before the node is destroyed (e.g. to close a bag).
    """
    rclpy.init(args=args)
    node: N | None = None
    code = 0
    try:
        node = make_node()
        spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except fatal as err:
        print(f"{name}: cannot run: {err}", file=sys.stderr)
        code = CONFIG_ERROR_EXIT
    finally:
        if node is not None:
            if on_exit is not None:
                on_exit(node)
            node.destroy_node()
        try_shutdown()
    sys.exit(code)
