"""Supervised training of the behaviour model on ORCA ground truth (its data: training_set.py).

    python -m personality_estimator.train --data FILE.npz --out FILE.pt

Loss: the error between the final velocity mu and the ground-truth ORCA velocity, plus
`intermediate_weight` times the error of the intermediate action mu_hat to the same target
(both in the subject's ego frame, m/s). The error is `loss`: "l2", the squared error (the
model predicts the conditional mean), or "l1", the length of the error vector (the spatial
median). Training can start from the weights of an earlier model (`init`, e.g. an L2 model
fine-tuned with L1, as `make train` does). ORCA people walk at exactly their preferred speed whenever nobody is in their way,
and slow down or swerve for people the model cannot see (beyond d_H); under L2 every
prediction is pulled toward those unforeseen slowdowns, so a free walker's predicted speed
sits 0.1-0.15 m/s below the true one and the personalities' speeds blur together. The
median keeps the prediction on the typical behaviour, which is what the estimator's robust
likelihood compares with. The validation split is by episode, so no
validation sample shares a trajectory with a training sample; training stops when the
validation loss has not improved for `patience_epochs` and keeps the best weights.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from .errors import ConfigError, DatasetError, EstimatorError
from .model import BehaviourModel, ModelConfig, count_parameters, load_model, save_model
from .training_set import HEADING_SOURCE_NAMES, TrainingSet

LOSSES = ("l2", "l1")
TENSOR_FIELDS = ("state", "rays", "neighbours", "neighbour_mask", "phi", "target_velocity_ego")   # what the model reads


@dataclass(frozen=True)
class TrainConfig:
    """Training settings."""

    seed: int = 0
    max_epochs: int = 200
    batch_size: int = 512
    learning_rate: float = 1e-3
    weight_decay: float = 0.0
    validation_fraction: float = 0.2      # share of episodes held out
    patience_epochs: int = 10             # early stopping
    min_improvement: float = 1e-3         # relative drop of the validation loss that counts
    intermediate_weight: float = 0.5      # auxiliary L2 on mu_hat
    num_threads: int = 1                  # tiny batches: a second thread costs more than it gives
    lr_decay_patience_epochs: int = 3     # halve the learning rate after this many flat epochs
    loss: str = "l2"                      # "l2" (squared error) or "l1" (length of the error vector)
    progress: bool = True
    model: ModelConfig = field(default_factory=ModelConfig)

    def __post_init__(self) -> None:
        for name in ("max_epochs", "batch_size", "patience_epochs", "num_threads", "lr_decay_patience_epochs"):
            if getattr(self, name) < 1:
                raise ConfigError(f"TrainConfig.{name} must be >= 1, got {getattr(self, name)!r}")
        if not self.learning_rate > 0:
            raise ConfigError(f"TrainConfig.learning_rate must be > 0, got {self.learning_rate!r}")
        if not 0.0 < self.validation_fraction < 1.0:
            raise ConfigError(f"TrainConfig.validation_fraction must be in (0, 1), got {self.validation_fraction!r}")
        if self.loss not in LOSSES:
            raise ConfigError(f"TrainConfig.loss must be one of {', '.join(LOSSES)}, got {self.loss!r}")
        for name in ("weight_decay", "min_improvement", "intermediate_weight"):
            if getattr(self, name) < 0:
                raise ConfigError(f"TrainConfig.{name} must be >= 0, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class TrainResult:
    """The trained model (best validation weights) and its record."""

    model: BehaviourModel
    train_losses: tuple[float, ...]          # per epoch, training objective
    validation_losses: tuple[float, ...]     # per epoch, same objective on validation
    best_epoch: int                          # 1-based
    stopped_early: bool
    baseline_validation_mse: float           # constant (mean training target) predictor
    validation_by_heading: dict[str, dict[str, float]]  # source -> final/intermediate MSE, cosine, count
    num_train: int
    num_validation: int
    duration_s: float

    @property
    def best_validation_loss(self) -> float:
        return self.validation_losses[self.best_epoch - 1]


def split_by_episode(episode: np.ndarray, validation_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(train indices, validation indices) with whole episodes on one side."""
    episodes = np.unique(episode)
    if len(episodes) < 2:
        raise DatasetError(f"need at least 2 episodes for a validation split, got {len(episodes)}")
    shuffled = np.random.default_rng(seed).permutation(episodes)
    num_validation = int(np.clip(round(validation_fraction * len(episodes)), 1, len(episodes) - 1))
    is_validation = np.isin(episode, shuffled[:num_validation])
    return np.flatnonzero(~is_validation), np.flatnonzero(is_validation)


def train(dataset: TrainingSet, config: TrainConfig = TrainConfig(), init: BehaviourModel | None = None) -> TrainResult:
    """Train a BehaviourModel on `dataset` (seeded, CPU): a fresh one, or one starting from `init`'s weights.

    `init` (left untouched) must have the sizes of `config.model`.
    """
    # A warm start needs equal sizes only: a speed-free model's weights may start an own-speed one.
    if init is not None and dataclasses.replace(init.config, own_speed=config.model.own_speed) != config.model:
        raise ConfigError(f"init model has config {init.config}, the training config says {config.model}")
    if dataset.own_speed != config.model.own_speed:
        raise ConfigError(f"the training set's inputs have own_speed={dataset.own_speed}, the model config says "
                          f"{config.model.own_speed}")
    start = time.perf_counter()
    previous_threads = torch.get_num_threads()
    torch.set_num_threads(config.num_threads)
    try:
        return _train(dataset, config, start, init)
    finally:
        torch.set_num_threads(previous_threads)


def _train(dataset: TrainingSet, config: TrainConfig, start: float, init: BehaviourModel | None = None) -> TrainResult:
    train_index, validation_index = split_by_episode(dataset.episode, config.validation_fraction, config.seed)
    tensors = {name: torch.from_numpy(getattr(dataset, name)) for name in TENSOR_FIELDS}
    torch.manual_seed(config.seed)
    model = BehaviourModel(config.model)
    if init is not None:
        model.load_state_dict(init.state_dict())
    optimiser = torch.optim.Adam(model.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)
    scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(
        optimiser, factor=0.5, patience=config.lr_decay_patience_epochs, threshold=config.min_improvement
    )
    shuffle = torch.Generator().manual_seed(config.seed)

    mean_target = tensors["target_velocity_ego"][train_index].mean(dim=0)
    baseline = float((tensors["target_velocity_ego"][validation_index] - mean_target).square().sum(-1).mean())

    train_losses: list[float] = []
    validation_losses: list[float] = []
    best_loss, best_epoch = float("inf"), 0
    best_state = {k: v.clone() for k, v in model.state_dict().items()}
    epochs = tqdm(range(1, config.max_epochs + 1), desc="train", unit="epoch", disable=not config.progress)
    stopped_early = False
    for epoch in epochs:
        model.train()
        order = torch.from_numpy(train_index)[torch.randperm(len(train_index), generator=shuffle)]
        total, seen = 0.0, 0
        for batch in torch.split(order, config.batch_size):
            final_loss, intermediate_loss = _batch_losses(model, tensors, batch, config.loss)
            loss = final_loss + config.intermediate_weight * intermediate_loss
            optimiser.zero_grad(set_to_none=True)
            torch.autograd.backward(loss)
            optimiser.step()
            total += float(loss.detach()) * len(batch)
            seen += len(batch)
        train_losses.append(total / seen)
        metrics = _evaluate(model, tensors, torch.from_numpy(validation_index))
        key = "mse" if config.loss == "l2" else "mean_error"
        validation_losses.append(metrics[f"final_{key}"] + config.intermediate_weight * metrics[f"intermediate_{key}"])
        scheduler.step(validation_losses[-1])
        epochs.set_postfix(train=f"{train_losses[-1]:.4f}", val=f"{validation_losses[-1]:.4f}")
        if not (math.isfinite(train_losses[-1]) and math.isfinite(validation_losses[-1])):
            raise EstimatorError(f"training diverged at epoch {epoch}: non-finite loss (lower learning_rate)")
        if validation_losses[-1] < best_loss * (1.0 - config.min_improvement):
            best_loss, best_epoch = validation_losses[-1], epoch
            best_state = {k: v.clone() for k, v in model.state_dict().items()}
        elif epoch - best_epoch >= config.patience_epochs:
            stopped_early = True
            break
    model.load_state_dict(best_state)
    model.eval()

    by_heading = evaluate(model, dataset, validation_index)
    return TrainResult(
        model=model,
        train_losses=tuple(train_losses),
        validation_losses=tuple(validation_losses),
        best_epoch=best_epoch,
        stopped_early=stopped_early,
        baseline_validation_mse=baseline,
        validation_by_heading=by_heading,
        num_train=len(train_index),
        num_validation=len(validation_index),
        duration_s=time.perf_counter() - start,
    )


def _batch_losses(
    model: BehaviourModel, tensors: dict[str, torch.Tensor], batch: torch.Tensor, loss: str = "l2"
) -> tuple[torch.Tensor, torch.Tensor]:
    mu_hat, mu = _predict(model, tensors, batch)
    target = tensors["target_velocity_ego"][batch]
    return _error(mu - target, loss), _error(mu_hat - target, loss)


def _error(difference: torch.Tensor, loss: str) -> torch.Tensor:
    """Mean squared error ("l2") or mean error length ("l1", smoothed at 0) of (B, 2) differences."""
    squared = difference.square().sum(-1)
    return squared.mean() if loss == "l2" else (squared + 1e-6).sqrt().mean()


def _predict(model: BehaviourModel, tensors: dict[str, torch.Tensor], batch: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    encoding = model.encode(tensors["state"][batch], tensors["rays"][batch],
                            tensors["neighbours"][batch], tensors["neighbour_mask"][batch])
    mu_hat = model.intermediate(encoding.latent, tensors["phi"][batch])
    return mu_hat, model.final(encoding.ray_code, mu_hat)


def evaluate(model: BehaviourModel, dataset: TrainingSet, index: np.ndarray | None = None) -> dict[str, dict[str, float]]:
    """Metrics of `_evaluate` per heading source ("goal", "estimated") over `index` (default: all)."""
    index = np.arange(len(dataset)) if index is None else np.asarray(index)
    tensors = {name: torch.from_numpy(getattr(dataset, name)) for name in TENSOR_FIELDS}
    by_heading = {}
    for code, name in HEADING_SOURCE_NAMES.items():
        subset = index[dataset.heading_source[index] == code]
        if len(subset):
            by_heading[name] = _evaluate(model, tensors, torch.from_numpy(subset))
    return by_heading


@torch.no_grad()
def _evaluate(model: BehaviourModel, tensors: dict[str, torch.Tensor], index: torch.Tensor) -> dict[str, float]:
    """Mean squared errors (m/s)^2 and mean error lengths (m/s) of mu and mu_hat, mean cosine of mu to the target."""
    model.eval()
    sums = {"final_mse": 0.0, "intermediate_mse": 0.0, "final_mean_error": 0.0, "intermediate_mean_error": 0.0,
            "final_cosine": 0.0}
    for batch in torch.split(index, 8192):
        mu_hat, mu = _predict(model, tensors, batch)
        target = tensors["target_velocity_ego"][batch]
        sums["final_mse"] += float((mu - target).square().sum(-1).sum())
        sums["intermediate_mse"] += float((mu_hat - target).square().sum(-1).sum())
        sums["final_mean_error"] += float((mu - target).norm(dim=-1).sum())
        sums["intermediate_mean_error"] += float((mu_hat - target).norm(dim=-1).sum())
        sums["final_cosine"] += float(torch.nn.functional.cosine_similarity(mu, target, dim=-1, eps=1e-6).sum())
    metrics = {name: value / max(len(index), 1) for name, value in sums.items()}
    metrics["count"] = float(len(index))
    return metrics


def machine_description() -> dict[str, Any]:
    """The machine a model was trained on (no host name)."""
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
    }


def write_model_card(path: Path, data_path: Path, dataset: TrainingSet, result: TrainResult,
                     config: TrainConfig, metadata: dict[str, Any]) -> None:
    """A Markdown summary of one trained model, for humans."""
    lines = [
        f"# Behaviour model `{path.with_suffix('.pt').name}`", "",
        f"- date (UTC): {metadata['date_utc']}",
        (f"- data: `{data_path}` ({len(dataset)} samples, {len(np.unique(dataset.episode))} episodes), "
         f"sha256 `{metadata['data_hash']}`"),
        f"- split by episode: {result.num_train} training / {result.num_validation} validation samples",
        f"- parameters: {metadata['parameters']}",
        (f"- epochs: {len(result.train_losses)} (best {result.best_epoch}, "
         f"{'early stop' if result.stopped_early else 'max_epochs reached'})"),
        (f"- training time: {result.duration_s:.1f} s on {metadata['machine']['processor']}, "
         f"{metadata['machine']['cpu_count']} CPUs, {config.num_threads} torch threads, "
         f"torch {metadata['machine']['torch']}"),
        "", "## Losses (ego frame; MSE in (m/s)^2, mean error in m/s)", "",
        (f"- best validation objective: {result.best_validation_loss:.5f} "
         f"({'squared error' if config.loss == 'l2' else 'mean error length'}: "
         f"final + {config.intermediate_weight} x intermediate)"),
        f"- constant predictor (mean training velocity), final MSE: {result.baseline_validation_mse:.5f}",
        f"- last training objective: {result.train_losses[-1]:.5f}",
        "", "Validation split:", "", *_metrics_table(result.validation_by_heading),
    ]
    if "init_model" in metadata:
        previous = metadata["init_model"]
        after = next(i for i, line in enumerate(lines) if line.startswith("- training time")) + 1
        lines.insert(after, (
            f"- initialised from `{previous['file']}` (trained {previous.get('date_utc', '?')} with loss "
            f"{previous.get('train_config', {}).get('loss', 'l2')}, {previous.get('duration_s', 0.0):.1f} s), "
            f"then trained with loss {config.loss}"))
    if "heldout_by_heading" in metadata:
        lines += ["", f"Held-out set `{metadata['heldout_file']}`:", "", *_metrics_table(metadata["heldout_by_heading"])]
    lines += ["", "## Configuration", "", "```json",
              json.dumps({"train": metadata["train_config"], "model": dataclasses.asdict(config.model),
                          "dataset": dataset.metadata}, indent=2, sort_keys=True),
              "```", ""]
    path.write_text("\n".join(lines))


def _metrics_table(by_heading: dict[str, dict[str, float]]) -> list[str]:
    lines = ["| heading source | samples | final MSE | intermediate MSE | final mean error | mean cosine |",
             "|---|---|---|---|---|---|"]
    for name, m in by_heading.items():
        lines.append(f"| {name} | {int(m['count'])} | {m['final_mse']:.5f} | {m['intermediate_mse']:.5f} "
                     f"| {m['final_mean_error']:.4f} | {m['final_cosine']:.4f} |")
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m personality_estimator.train", description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True, help="training set (.npz, TrainingSet.save)")
    parser.add_argument("--out", type=Path, required=True, help="weights file to write (.pt); the model card goes beside it (.md)")
    defaults = TrainConfig()
    parser.add_argument("--heldout", type=Path, help="optional held-out set (.npz) to report per heading source")
    parser.add_argument("--seed", type=int, default=defaults.seed)
    parser.add_argument("--max-epochs", type=int, default=defaults.max_epochs)
    parser.add_argument("--batch-size", type=int, default=defaults.batch_size)
    parser.add_argument("--learning-rate", type=float, default=defaults.learning_rate)
    parser.add_argument("--patience-epochs", type=int, default=defaults.patience_epochs)
    parser.add_argument("--validation-fraction", type=float, default=defaults.validation_fraction)
    parser.add_argument("--num-threads", type=int, default=defaults.num_threads)
    parser.add_argument("--loss", choices=LOSSES, default=defaults.loss,
                        help="training error: l2 (squared, conditional mean) or l1 (error length, median)")
    parser.add_argument("--init", type=Path, help="start from this model's weights (.pt) instead of fresh ones")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    try:
        config = TrainConfig(
            seed=args.seed, max_epochs=args.max_epochs, batch_size=args.batch_size, learning_rate=args.learning_rate,
            patience_epochs=args.patience_epochs, validation_fraction=args.validation_fraction,
            num_threads=args.num_threads, loss=args.loss, progress=not args.no_progress,
        )
        dataset = TrainingSet.load(args.data)
        # the inputs the set was built with decide the model's (features.build_features)
        config = dataclasses.replace(config, model=ModelConfig(own_speed=dataset.own_speed))
        heldout = TrainingSet.load(args.heldout) if args.heldout else None
        init, init_metadata = load_model(args.init) if args.init else (None, {})
        result = train(dataset, config, init)
        train_config = {k: v for k, v in dataclasses.asdict(config).items() if k != "model"}
        metadata = {
            "data_file": str(args.data),
            "data_hash": dataset.data_hash(),
            "dataset_metadata": dataset.metadata,
            "date_utc": datetime.now(UTC).isoformat(timespec="seconds"),
            "train_config": train_config,
            "parameters": count_parameters(result.model),
            "train_losses": list(result.train_losses),
            "validation_losses": list(result.validation_losses),
            "best_epoch": result.best_epoch,
            "baseline_validation_mse": result.baseline_validation_mse,
            "validation_by_heading": result.validation_by_heading,
            "duration_s": result.duration_s,
            "machine": machine_description() | {"torch_threads": config.num_threads},
        }
        if args.init:
            metadata["init_model"] = {"file": str(args.init)} | {
                k: init_metadata[k] for k in ("date_utc", "data_hash", "train_config", "duration_s", "best_epoch")
                if k in init_metadata}
        if heldout is not None:
            metadata["heldout_file"] = str(args.heldout)
            metadata["heldout_by_heading"] = evaluate(result.model, heldout)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        save_model(args.out, result.model, config.model, metadata)
        write_model_card(args.out.with_suffix(".md"), args.data, dataset, result, config, metadata)
    except (EstimatorError, OSError) as err:
        print(f"train: {err}", file=sys.stderr)
        return 2
    print(f"train: wrote {args.out} (best validation loss {result.best_validation_loss:.5f}, "
          f"baseline {result.baseline_validation_mse:.5f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
