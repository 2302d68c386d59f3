"""Test-session setup shared by every test file."""

import os

import pytest

from crowd_sim_node.orchestrate import allocate_domain_id

# Tests that spin nodes in-process get a ROS domain of their own, so two suites running at
# once (or a run of `make run` beside `make test`) never see each other's topics. The lease
# lives as long as the test session.
if "ROS_DOMAIN_ID" not in os.environ:
    _DOMAIN = allocate_domain_id()
    os.environ["ROS_DOMAIN_ID"] = str(_DOMAIN.domain_id)


@pytest.fixture()
def ros():
    """Starts rclpy with `-p name:=value` overrides (as a parameters file would give them)."""
    import rclpy

    def start(**params) -> None:
        overrides = [arg for k, v in params.items() for arg in ("-p", f"{k}:={v}")]
        rclpy.init(args=["--ros-args", *overrides] if overrides else None)
    yield start
    rclpy.try_shutdown()
