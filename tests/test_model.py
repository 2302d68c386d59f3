"""Behaviour model: shapes, phi enters late, save/load and its errors."""

from pathlib import Path

import numpy as np
import pytest
import torch
from personality_estimator.errors import ConfigError, ModelLoadError
from personality_estimator.features import NEIGHBOUR_CHANNELS, STATE_SIZE, Features
from personality_estimator.model import (
    BehaviourModel,
    ModelConfig,
    WindowConv1d,
    count_parameters,
    load_model,
    save_model,
)
from personality_estimator.units import MAX_NEIGHBOURS, NUM_RAYS, T_H

torch.set_num_threads(1)


def random_features(count: int, seed: int = 0) -> Features:
    rng = np.random.default_rng(seed)
    mask = (rng.random((count, MAX_NEIGHBOURS)) < 0.5).astype(np.float32)
    mask[0] = 0.0                                    # one subject alone
    neighbours = rng.normal(0, 2, (count, MAX_NEIGHBOURS, T_H, NEIGHBOUR_CHANNELS)).astype(np.float32)
    return Features(
        state=rng.normal(0, 1, (count, STATE_SIZE)).astype(np.float32),
        rays=rng.uniform(0, 1, (count, NUM_RAYS)).astype(np.float32),
        neighbours=neighbours * mask[:, :, None, None],
        neighbour_mask=mask,
        facing_yaw=rng.uniform(-np.pi, np.pi, count).astype(np.float32),
    )


@pytest.fixture(scope="module")
def model() -> BehaviourModel:
    torch.manual_seed(0)
    return BehaviourModel(ModelConfig()).eval()


def test_shapes_and_size(model: BehaviourModel) -> None:
    f = random_features(6)
    grid = torch.randn(4, 3)
    with torch.no_grad():
        encoding = model.encode_features(f)
        assert encoding.latent.shape == (6, model.config.latent_size)
        assert encoding.ray_code.shape == (6, model.config.ray_code_size)
        mu_hat, mu = model(f, grid[0])
        assert mu_hat.shape == mu.shape == (6, 2)
        mu_hat_all, mu_all = model.predict_all(f, grid)
        assert mu_hat_all.shape == mu_all.shape == (6, 4, 2)
        assert torch.all(torch.isfinite(mu_all))
    assert 10_000 < count_parameters(model) < 60_000


def test_intermediate_all_equals_looping_over_phi(model: BehaviourModel) -> None:
    f = random_features(5, seed=1)
    grid = torch.randn(7, 3) * 0.5
    with torch.no_grad():
        encoding = model.encode_features(f)
        all_at_once = model.intermediate_all(encoding.latent, grid)
        looped = torch.stack([model.intermediate(encoding.latent, phi) for phi in grid], dim=1)
        torch.testing.assert_close(all_at_once, looped, rtol=1e-5, atol=1e-6)
        final_all = model.final(encoding.ray_code, all_at_once)
        final_looped = torch.stack([model.final(encoding.ray_code, looped[:, j]) for j in range(7)], dim=1)
        torch.testing.assert_close(final_all, final_looped, rtol=1e-5, atol=1e-6)
        # phi actually matters.
        assert not torch.allclose(all_at_once[:, 0], all_at_once[:, 1])


def test_encoder_does_not_depend_on_phi(model: BehaviourModel) -> None:
    f = random_features(3, seed=2)
    phi = torch.zeros(3, 3, requires_grad=True)
    encoding = model.encode_features(f)
    mu_hat = model.intermediate(encoding.latent, phi)
    # The encoding graph has no path from phi: gradients of z w.r.t. phi do not exist.
    assert torch.autograd.grad(encoding.latent.sum(), phi, allow_unused=True)[0] is None
    assert torch.autograd.grad(mu_hat.sum(), phi)[0].abs().sum() > 0


def test_batch_rows_are_independent(model: BehaviourModel) -> None:
    f = random_features(8, seed=3)
    with torch.no_grad():
        batch = model.encode_features(f).latent
        row = model.encode_features(Features(*(a[4:5] for a in (f.state, f.rays, f.neighbours,
                                                                f.neighbour_mask, f.facing_yaw)))).latent
    torch.testing.assert_close(batch[4:5], row, rtol=1e-5, atol=1e-6)


def test_missing_neighbours_are_ignored(model: BehaviourModel) -> None:
    f = random_features(4, seed=4)
    noisy = f.neighbours + (1.0 - f.neighbour_mask)[:, :, None, None] * 99.0     # garbage in empty slots
    with torch.no_grad():
        clean = model.encode_features(f).latent
        dirty = model.encode_features(Features(f.state, f.rays, noisy, f.neighbour_mask, f.facing_yaw)).latent
    torch.testing.assert_close(clean, dirty)


def test_save_load_round_trip(model: BehaviourModel, tmp_path: Path) -> None:
    path = tmp_path / "model.pt"
    save_model(path, model, model.config, {"data_hash": "abc", "losses": [0.5, 0.25]})
    loaded, metadata = load_model(path)
    assert metadata == {"data_hash": "abc", "losses": [0.5, 0.25]}
    assert loaded.config == model.config and not loaded.training
    f = random_features(3, seed=5)
    grid = torch.randn(2, 3)
    with torch.no_grad():
        torch.testing.assert_close(loaded.predict_all(f, grid)[1], model.predict_all(f, grid)[1])


def test_missing_corrupt_and_mismatched_files(model: BehaviourModel, tmp_path: Path) -> None:
    with pytest.raises(ModelLoadError, match="not found"):
        load_model(tmp_path / "absent.pt")
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"this is not a torch file")
    with pytest.raises(ModelLoadError, match="corrupt"):
        load_model(corrupt)
    truncated = tmp_path / "truncated.pt"
    save_model(truncated, model, model.config, {})
    truncated.write_bytes(truncated.read_bytes()[:2000])
    with pytest.raises(ModelLoadError, match="corrupt"):
        load_model(truncated)
    # Weights of a smaller model under the default config's name.
    small = BehaviourModel(ModelConfig(head_hidden=16))
    mismatched = tmp_path / "mismatched.pt"
    save_model(mismatched, small, ModelConfig(), {})
    with pytest.raises(ModelLoadError, match="do not match"):
        load_model(mismatched)
    other_rays = tmp_path / "rays.pt"
    save_model(other_rays, BehaviourModel(ModelConfig(num_rays=16)), ModelConfig(num_rays=16), {})
    with pytest.raises(ModelLoadError, match="num_rays=16"):
        load_model(other_rays)
    not_a_model = tmp_path / "tensor.pt"
    torch.save({"weights": torch.zeros(3)}, not_a_model)
    with pytest.raises(ModelLoadError, match="expected entries"):
        load_model(not_a_model)


def test_bad_config_fails_at_construction() -> None:
    with pytest.raises(ConfigError, match="latent_size"):
        ModelConfig(latent_size=0)


def test_window_conv_equals_torch_conv1d() -> None:
    torch.manual_seed(1)
    window = WindowConv1d(3, 4, kernel_size=5, stride=2)
    reference = torch.nn.Conv1d(3, 4, kernel_size=5, stride=2, padding=2)
    reference.load_state_dict(window.state_dict())                  # same parameter names and shapes
    x = torch.randn(6, 3, NUM_RAYS)
    torch.testing.assert_close(window(x.transpose(1, 2)), reference(x).transpose(1, 2), rtol=1e-5, atol=1e-6)


def test_ray_encoder_matches_a_conv1d_network(model: BehaviourModel) -> None:
    """The ray encoder is exactly Conv1d-ReLU-Conv1d-ReLU-Flatten-Linear-ReLU with the same weights."""
    rays = torch.rand(5, NUM_RAYS)
    conv_a, conv_b = model.ray_conv[0], model.ray_conv[2]
    x = torch.relu(torch.nn.functional.conv1d(rays.unsqueeze(1), conv_a.weight, conv_a.bias, stride=2, padding=2))
    x = torch.relu(torch.nn.functional.conv1d(x, conv_b.weight, conv_b.bias, stride=2, padding=1))
    with torch.no_grad():
        torch.testing.assert_close(model.encode_rays(rays), model.ray_encoder(x.flatten(1)), rtol=1e-5, atol=1e-6)

