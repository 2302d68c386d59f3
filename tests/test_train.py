"""Training: the data format, learning a phi-dependent behaviour, determinism, the CLI."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from personality_estimator.errors import ConfigError, DatasetError
from personality_estimator.features import NEIGHBOUR_CHANNELS, STATE_SIZE, Features
from personality_estimator.model import ModelConfig, load_model
from personality_estimator.train import TrainConfig, main, split_by_episode, train
from personality_estimator.training_set import HEADING_ESTIMATED, HEADING_FROM_GOAL, TrainingSet
from personality_estimator.units import MAX_NEIGHBOURS, NUM_RAYS, T_H

TINY_MODEL = ModelConfig(state_hidden=16, ray_channels=4, ray_code_size=16, neighbour_hidden=8,
                         latent_size=32, head_hidden=32, filter_hidden=16)


def synthetic_set(num_samples: int, num_episodes: int, seed: int = 0) -> TrainingSet:
    """Velocity along the (ego) heading at speed 1 + 2 P, turned by E radians."""
    rng = np.random.default_rng(seed)
    state = rng.normal(0, 0.3, (num_samples, STATE_SIZE))
    angle = rng.uniform(-np.pi / 2, np.pi / 2, num_samples)
    state[:, -2:] = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    phi = rng.uniform(-0.3, 0.3, (num_samples, 3))
    turned = angle + phi[:, 1]
    target = (1.0 + 2.0 * phi[:, :1]) * np.stack([np.cos(turned), np.sin(turned)], axis=1)
    mask = (rng.random((num_samples, MAX_NEIGHBOURS)) < 0.3).astype(np.float32)
    features = Features(
        state=state.astype(np.float32),
        rays=rng.uniform(0, 1, (num_samples, NUM_RAYS)).astype(np.float32),
        neighbours=(rng.normal(0, 1, (num_samples, MAX_NEIGHBOURS, T_H, NEIGHBOUR_CHANNELS))
                    * mask[:, :, None, None]).astype(np.float32),
        neighbour_mask=mask,
        facing_yaw=np.zeros(num_samples, dtype=np.float32),
    )
    episode = np.sort(rng.integers(0, num_episodes, num_samples))
    source = np.where(rng.random(num_samples) < 0.5, HEADING_FROM_GOAL, HEADING_ESTIMATED)
    return TrainingSet.from_features(features, phi, target, episode, source,
                                     {"generator": "synthetic", "seed": seed, "counts": {"samples": num_samples}})


def test_learns_phi_dependent_velocity_well_below_the_baseline() -> None:
    data = synthetic_set(2000, 40)
    result = train(data, TrainConfig(seed=0, max_epochs=20, batch_size=128, learning_rate=3e-3,
                                     patience_epochs=5, num_threads=1, progress=False, model=TINY_MODEL))
    final = {name: m["final_mse"] for name, m in result.validation_by_heading.items()}
    assert set(final) == {"goal", "estimated"}
    overall = sum(m["final_mse"] * m["count"] for m in result.validation_by_heading.values()) / result.num_validation
    assert overall < 0.05 * result.baseline_validation_mse, (overall, result.baseline_validation_mse)
    assert result.validation_losses[result.best_epoch - 1] == min(result.validation_losses)
    # The learned speed follows P: the model is really conditioned on phi.
    with torch.no_grad():
        encoding = result.model.encode_features(data.features)
        slow = result.model.final(encoding.ray_code, result.model.intermediate(encoding.latent, torch.tensor([-0.3, 0.0, 0.0])))
        fast = result.model.final(encoding.ray_code, result.model.intermediate(encoding.latent, torch.tensor([0.3, 0.0, 0.0])))
    assert fast.norm(dim=-1).mean() - slow.norm(dim=-1).mean() > 0.8      # truth: 1.6 - 0.4 = 1.2


def test_training_is_deterministic_for_a_seed() -> None:
    data = synthetic_set(600, 8, seed=1)
    config = TrainConfig(seed=3, max_epochs=3, batch_size=64, num_threads=1, progress=False, model=TINY_MODEL)
    a, b = train(data, config), train(data, config)
    assert a.train_losses == b.train_losses and a.validation_losses == b.validation_losses
    for (name, x), (_, y) in zip(a.model.state_dict().items(), b.model.state_dict().items()):
        assert torch.equal(x, y), name
    c = train(data, dataclasses.replace(config, seed=4))
    assert c.train_losses != a.train_losses


def test_l1_loss_learns_the_median_not_the_mean() -> None:
    """Targets at speed 1 + 2 P, but a fifth of them stopped dead: L1 keeps to the walkers."""
    data = synthetic_set(2000, 40)
    stopped = np.random.default_rng(5).random(len(data)) < 0.2
    target = np.where(stopped[:, None], 0.0, data.target_velocity_ego).astype(np.float32)
    data = dataclasses.replace(data, target_velocity_ego=target)
    speeds = {}
    for loss in ("l2", "l1"):
        result = train(data, TrainConfig(seed=0, max_epochs=15, batch_size=128, learning_rate=3e-3, loss=loss,
                                         patience_epochs=5, num_threads=1, progress=False, model=TINY_MODEL))
        with torch.no_grad():
            encoding = result.model.encode_features(data.features)
            zero = torch.zeros(len(data), 3)
            speeds[loss] = float(result.model.final(encoding.ray_code, result.model.intermediate(encoding.latent, zero))
                                 .norm(dim=-1).mean())
    assert speeds["l1"] > 0.9 and speeds["l2"] < 0.9, speeds      # walkers: 1.0; mean with the stopped: 0.8
    with pytest.raises(ConfigError, match="loss"):
        TrainConfig(loss="l3")


def test_the_inputs_of_the_set_and_the_model_must_agree_on_own_speed() -> None:
    data = synthetic_set(200, 4)
    speed_data = dataclasses.replace(data, metadata={"config": {"own_speed": True}})
    with pytest.raises(ConfigError, match="own_speed=True"):
        train(speed_data, TrainConfig(max_epochs=1, progress=False, model=TINY_MODEL))
    speed_model = dataclasses.replace(TINY_MODEL, own_speed=True)
    with pytest.raises(ConfigError, match="own_speed=False"):
        train(data, TrainConfig(max_epochs=1, progress=False, model=speed_model))
    # a speed-free model's weights may start an own-speed one (same sizes)
    first = train(data, TrainConfig(max_epochs=1, progress=False, model=TINY_MODEL)).model
    warm = train(speed_data, TrainConfig(max_epochs=1, progress=False, model=speed_model), init=first).model
    assert warm.config.own_speed
    with pytest.raises(ConfigError, match="must be a bool"):
        ModelConfig(own_speed=1)  # type: ignore[arg-type]


def test_split_keeps_episodes_whole() -> None:
    episode = np.repeat(np.arange(10), 7)
    train_index, validation_index = split_by_episode(episode, 0.3, seed=0)
    assert len(set(episode[train_index]) & set(episode[validation_index])) == 0
    assert len(set(episode[validation_index])) == 3 and len(train_index) + len(validation_index) == 70
    with pytest.raises(DatasetError, match="at least 2 episodes"):
        split_by_episode(np.zeros(5, dtype=np.int64), 0.2, seed=0)


def test_training_set_round_trip_and_errors(tmp_path: Path) -> None:
    data = synthetic_set(50, 3)
    path = tmp_path / "set.npz"
    data.save(path)
    loaded = TrainingSet.load(path)
    assert loaded.data_hash() == data.data_hash() and loaded.metadata == data.metadata
    both = TrainingSet.concatenate([data, data], {"parts": 2})
    assert len(both) == 100 and both.metadata == {"parts": 2}

    with pytest.raises(DatasetError, match="not found"):
        TrainingSet.load(tmp_path / "absent.npz")
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(b"PK\x03\x04 definitely not a zip")
    with pytest.raises(DatasetError, match="corrupt"):
        TrainingSet.load(corrupt)
    arrays = {name: np.load(path)[name] for name in np.load(path).files}
    for change, message in (
        ({"format_version": np.int64(99)}, "format version 99"),
        ({"rays": arrays["rays"][:, :5]}, "'rays' must be float32"),
        ({"phi": arrays["phi"].astype(np.float64)}, "'phi' must be float32"),
        ({"heading_source": np.full(50, 7, dtype=np.int8)}, "heading_source values"),
        ({"metadata_json": np.str_("{not json")}, "metadata_json"),
    ):
        bad = tmp_path / "bad.npz"
        np.savez(bad, **(arrays | change))
        with pytest.raises(DatasetError, match=message):
            TrainingSet.load(bad)
    np.savez(tmp_path / "short.npz", **{k: v for k, v in arrays.items() if k != "episode"})
    with pytest.raises(DatasetError, match="lacks fields: episode"):
        TrainingSet.load(tmp_path / "short.npz")
    with pytest.raises(ConfigError, match="validation_fraction"):
        TrainConfig(validation_fraction=1.0)


def test_cli_writes_weights_and_model_card(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data_path = tmp_path / "data.npz"
    synthetic_set(300, 6).save(data_path)
    heldout_path = tmp_path / "heldout.npz"
    synthetic_set(100, 2, seed=7).save(heldout_path)
    out = tmp_path / "models" / "behaviour.pt"
    assert main(["--data", str(data_path), "--heldout", str(heldout_path), "--out", str(out), "--max-epochs", "2",
                 "--num-threads", "1", "--no-progress"]) == 0
    _, metadata = load_model(out)
    assert metadata["data_hash"] == TrainingSet.load(data_path).data_hash()
    assert len(metadata["train_losses"]) == 2 and metadata["dataset_metadata"]["generator"] == "synthetic"
    card = out.with_suffix(".md").read_text()
    assert "training time" in card and card.count("| goal |") == 2 and card.count("| estimated |") == 2
    assert set(metadata["heldout_by_heading"]) == {"goal", "estimated"}
    json.dumps(metadata)
    assert main(["--data", str(tmp_path / "absent.npz"), "--out", str(out), "--no-progress"]) == 2
    assert "training set not found" in capsys.readouterr().err
