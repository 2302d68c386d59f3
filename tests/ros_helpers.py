"""Helpers of the in-process node tests."""

import time


def spin_until(executor, condition, timeout_s: float = 20.0) -> bool:
    """Spin until `condition()` holds (True) or `timeout_s` passes (False)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)
        if condition():
            return True
    return False
