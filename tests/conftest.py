"""Test-session setup shared by every test file."""

import os

import pytest

from crowd_tools.orchestrate_processes import allocate_domain_id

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


@pytest.fixture()
def model_file(tmp_path):
    """A tiny untrained behaviour model on disk (fast to load and to run)."""
    import torch
    from personality_estimator.model import BehaviourModel, ModelConfig, save_model

    torch.manual_seed(0)
    config = ModelConfig(state_hidden=8, ray_channels=2, ray_code_size=8, neighbour_hidden=8, latent_size=8,
                         head_hidden=8, filter_hidden=8)
    path = tmp_path / "tiny.pt"
    save_model(path, BehaviourModel(config), config, {"calibration": {"sigma_mps": 0.2, "sigma_speed_mps": 0.2, "alpha": 50.0}})
    return path
