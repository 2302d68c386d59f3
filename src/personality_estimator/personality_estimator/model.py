"""The personality-conditioned behaviour model: NN_F (encoder + phi head) and NN_f (torch).

    z        = encoder(s_i, o_i)                 phi-free, once per subject
    mu_hat   = head(z, phi)                      intermediate action, ego frame, m/s
    mu       = mu_hat + filter(ray_code, mu_hat) NN_f, the collision-avoiding velocity

phi enters only in the head, so scoring M personalities costs one encoder pass plus M small
head passes (`intermediate_all`); the head's first layer is split into a z part and a phi
part so even that layer runs once per subject and once per personality. NN_f sees the
subject's encoded rays (computed once, reused for all M) and works on (B, 2) or (B, M, 2).

Inputs are rescaled inside the model by fixed constants of `ModelConfig`, so `Features`
stay in SI units.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import nn

from . import personality
from .errors import ConfigError, EstimatorError, ModelLoadError
from .features import NEIGHBOUR_CHANNELS, Features
from .units import D_H_M, DT_S, NUM_RAYS, T_H

MODEL_FILE_VERSION = 1


@dataclass(frozen=True)
class ModelConfig:
    """Sizes of the behaviour model (defaults: about 27k parameters) and its input scales."""

    num_rays: int = NUM_RAYS             # m rays of the LiDAR-like sensing
    history_steps: int = T_H             # T_H
    state_hidden: int = 32               # MLP over s_i
    ray_channels: int = 8                # 1-D conv over the rays (two stride-2 layers)
    ray_code_size: int = 32              # l_i as NN_f sees it
    neighbour_hidden: int = 32           # GRU over each neighbour history
    latent_size: int = 64                # z, the phi-free encoding
    head_hidden: int = 64                # NN_F's phi head
    filter_hidden: int = 32              # NN_f
    speed_scale_mps: float = 1.5         # velocities are divided by this
    distance_scale_m: float = D_H_M / 2  # neighbour positions are divided by this
    phi_scale: float = 2.0               # the prior's PEN spread is 0.3-0.6 per factor
    own_speed: bool = False              # the state carries the own velocity's length (features.build_features)

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if field.type in (bool, "bool"):
                if not isinstance(value, bool):
                    raise ConfigError(f"ModelConfig.{field.name} must be a bool, got {value!r}")
            elif not value > 0:
                raise ConfigError(f"ModelConfig.{field.name} must be > 0, got {value!r}")

    @property
    def state_size(self) -> int:
        return 2 + 2 * self.history_steps + 2


class WindowConv1d(nn.Module):
    """1-D convolution, zero 'same' padding, on channels-last input (B, L, C_in) -> (B, L_out, C_out).

    The same maths and the same parameters (`weight` (C_out, C_in, k), `bias`) as nn.Conv1d,
    so weight files are interchangeable; written as strided windows times one matrix because
    torch's CPU Conv1d costs milliseconds at these tiny sizes, about 100x more than this.
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, stride: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.empty(out_channels, in_channels, kernel_size))
        self.bias = nn.Parameter(torch.empty(out_channels))
        # nn.Conv1d's initialisation
        nn.init.kaiming_uniform_(self.weight, a=math.sqrt(5))
        bound = 1.0 / math.sqrt(in_channels * kernel_size)
        nn.init.uniform_(self.bias, -bound, bound)
        self.kernel_size, self.stride = kernel_size, stride

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        pad = self.kernel_size // 2
        windows = nn.functional.pad(x, (0, 0, pad, pad)).unfold(1, self.kernel_size, self.stride)  # (B, L_out, C, k)
        flat_weight = self.weight.reshape(self.weight.shape[0], -1)                              # (C_out, C * k)
        out: torch.Tensor = nn.functional.linear(windows.reshape(*windows.shape[:2], -1), flat_weight, self.bias)
        return out


class Encoding(NamedTuple):
    """phi-free encoding of B subjects."""

    latent: torch.Tensor     # (B, latent_size) z
    ray_code: torch.Tensor   # (B, ray_code_size) l_i for NN_f


class BehaviourModel(nn.Module):
    """NN_F and NN_f. Shapes: B subjects, M personalities, K neighbours, T_H steps."""

    state_scale: torch.Tensor
    neighbour_scale: torch.Tensor

    def __init__(self, config: ModelConfig = ModelConfig()) -> None:
        super().__init__()
        self.config = config
        c = config
        self.state_encoder = nn.Sequential(
            nn.Linear(c.state_size, c.state_hidden), nn.ReLU(),
            nn.Linear(c.state_hidden, c.state_hidden), nn.ReLU(),
        )
        self.ray_conv = nn.Sequential(
            WindowConv1d(1, c.ray_channels, kernel_size=5, stride=2), nn.ReLU(),
            WindowConv1d(c.ray_channels, c.ray_channels, kernel_size=3, stride=2), nn.ReLU(),
        )
        conv_length = math.ceil(math.ceil(c.num_rays / 2) / 2)
        self.ray_encoder = nn.Sequential(nn.Linear(c.ray_channels * conv_length, c.ray_code_size), nn.ReLU())
        self.neighbour_rnn = nn.GRU(NEIGHBOUR_CHANNELS, c.neighbour_hidden, batch_first=True)
        pooled = 2 * c.neighbour_hidden + 1        # masked mean, masked max, neighbour count
        self.fuse = nn.Sequential(
            nn.Linear(c.state_hidden + c.ray_code_size + pooled, c.latent_size), nn.ReLU()
        )
        # Head: first layer split so z and phi are projected separately, then summed.
        self.head_latent = nn.Linear(c.latent_size, c.head_hidden)
        self.head_phi = nn.Linear(3, c.head_hidden, bias=False)
        self.head_rest = nn.Sequential(
            nn.ReLU(), nn.Linear(c.head_hidden, c.head_hidden), nn.ReLU(), nn.Linear(c.head_hidden, 2)
        )
        self.filter_rays = nn.Linear(c.ray_code_size, c.filter_hidden)
        self.filter_action = nn.Linear(2, c.filter_hidden, bias=False)
        self.filter_rest = nn.Sequential(
            nn.ReLU(), nn.Linear(c.filter_hidden, c.filter_hidden), nn.ReLU(), nn.Linear(c.filter_hidden, 2)
        )
        # The state holds unit vectors unless own_speed; these divisors stay as they were for
        # velocities so that trained files keep their meaning.
        speed, step = c.speed_scale_mps, c.speed_scale_mps * DT_S
        state_scale = [speed] * 2 + [step] * (2 * c.history_steps) + [1.0, 1.0]
        self.register_buffer("state_scale", torch.tensor(state_scale), persistent=False)
        neighbour_scale = [c.distance_scale_m] * 2 + [speed] * 2
        self.register_buffer("neighbour_scale", torch.tensor(neighbour_scale), persistent=False)

    # --- encoder (phi-free) -------------------------------------------------------------
    def encode_rays(self, rays: torch.Tensor) -> torch.Tensor:
        """Ray code (..., ray_code_size) from rays (..., num_rays) in range / d_H."""
        lead = rays.shape[:-1]
        channels_last = self.ray_conv(rays.reshape(-1, rays.shape[-1], 1))          # (B, L_out, C)
        flat = channels_last.transpose(1, 2).flatten(1)                             # nn.Conv1d's (C, L) order
        code: torch.Tensor = self.ray_encoder(flat)
        return code.reshape(*lead, -1)

    def encode(
        self,
        state: torch.Tensor,
        rays: torch.Tensor,
        neighbours: torch.Tensor,
        neighbour_mask: torch.Tensor,
    ) -> Encoding:
        """Encode B subjects: state (B, S), rays (B, R), neighbours (B, K, T_H, 4), mask (B, K)."""
        num_subjects, num_neighbours = neighbour_mask.shape
        state_code = self.state_encoder(state / self.state_scale)
        ray_code = self.encode_rays(rays)

        sequences = (neighbours / self.neighbour_scale).reshape(num_subjects * num_neighbours, -1, NEIGHBOUR_CHANNELS)
        present = neighbour_mask.reshape(-1) > 0.5
        hidden = sequences.new_zeros(num_subjects * num_neighbours, self.config.neighbour_hidden)
        if bool(present.any()):      # run the GRU only on neighbours that exist
            _, last = self.neighbour_rnn(sequences[present])
            hidden = hidden.index_put((present,), last[0])
        return self.fuse_codes(state_code, ray_code, hidden.reshape(num_subjects, num_neighbours, -1), neighbour_mask)

    def fuse_codes(self, state_code: torch.Tensor, ray_code: torch.Tensor, neighbour_codes: torch.Tensor,
                   neighbour_mask: torch.Tensor) -> Encoding:
        """The encoding from the state and ray codes and the per-neighbour GRU codes (B, K, H), pooled
        over the neighbours present in the mask (B, K): masked mean, masked max and the share of K
        present. The planner, which computes pair codes its own way, pools through this too."""
        mask = neighbour_mask.unsqueeze(-1)
        count = mask.sum(dim=1)
        mean = (neighbour_codes * mask).sum(dim=1) / count.clamp(min=1.0)
        peak = neighbour_codes.masked_fill(mask < 0.5, -torch.inf).amax(dim=1)
        peak = torch.where(count > 0, peak, torch.zeros_like(peak))
        pooled = torch.cat([mean, peak, count / max(neighbour_mask.shape[1], 1)], dim=1)
        return Encoding(self.fuse(torch.cat([state_code, ray_code, pooled], dim=1)), ray_code)

    def encode_features(self, features: Features) -> Encoding:
        """`encode` on a numpy `Features` record (no copy)."""
        return self.encode(*features_to_tensors(features))

    # --- NN_F's phi head ----------------------------------------------------------------
    def intermediate(self, latent: torch.Tensor, phi: torch.Tensor) -> torch.Tensor:
        """Intermediate action mu_hat (B, 2), ego frame m/s, for phi (B, 3) or (3,)."""
        phi_term = self.head_phi(phi * self.config.phi_scale)
        mu_hat: torch.Tensor = self.head_rest(self.head_latent(latent) + phi_term)
        return mu_hat

    def intermediate_all(self, latent: torch.Tensor, grid: torch.Tensor) -> torch.Tensor:
        """mu_hat (B, M, 2) for every personality of `grid` (M, 3), one encoder pass."""
        latent_term = self.head_latent(latent).unsqueeze(1)                 # (B, 1, h)
        phi_term = self.head_phi(grid * self.config.phi_scale).unsqueeze(0)  # (1, M, h)
        mu_hat: torch.Tensor = self.head_rest(latent_term + phi_term)
        return mu_hat

    # --- NN_f ---------------------------------------------------------------------------
    def final(self, ray_code: torch.Tensor, mu_hat: torch.Tensor) -> torch.Tensor:
        """Final velocity mu, same shape as mu_hat (..., 2) or (..., M, 2); ray_code (..., C)."""
        ray_term = self.filter_rays(ray_code)
        if mu_hat.dim() == ray_code.dim() + 1:      # one ray code for all M personalities
            ray_term = ray_term.unsqueeze(-2)
        scale = self.config.speed_scale_mps
        correction: torch.Tensor = self.filter_rest(ray_term + self.filter_action(mu_hat / scale))
        return mu_hat + correction * scale

    # --- conveniences -------------------------------------------------------------------
    def forward(self, features: Features, phi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mu_hat, mu), each (B, 2) ego frame m/s, for phi (B, 3) or (3,)."""
        encoding = self.encode_features(features)
        mu_hat = self.intermediate(encoding.latent, phi)
        return mu_hat, self.final(encoding.ray_code, mu_hat)

    def predict_all(self, features: Features, grid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mu_hat, mu), each (B, M, 2) ego frame m/s, for every personality of grid (M, 3)."""
        encoding = self.encode_features(features)
        mu_hat = self.intermediate_all(encoding.latent, grid)
        return mu_hat, self.final(encoding.ray_code, mu_hat)


def features_to_tensors(features: Features) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """(state, rays, neighbours, neighbour_mask) as float32 tensors sharing numpy memory."""
    return tuple(  # type: ignore[return-value]
        torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))
        for a in (features.state, features.rays, features.neighbours, features.neighbour_mask)
    )


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def save_model(path: str | Path, model: BehaviourModel, config: ModelConfig, metadata: dict[str, Any]) -> None:
    """Write weights, config and metadata (JSON-serialisable) to one `.pt` file."""
    try:
        metadata_json = json.dumps(metadata, sort_keys=True)
    except (TypeError, ValueError) as err:
        raise EstimatorError(f"model metadata is not JSON-serialisable: {err}") from err
    payload = {
        "format_version": MODEL_FILE_VERSION,
        "config": dataclasses.asdict(config),
        "state_dict": model.state_dict(),
        "metadata_json": metadata_json,
    }
    torch.save(payload, Path(path))


def personality_space_of(metadata: dict[str, Any]) -> personality.ParameterSpace:
    """The PEN <-> ORCA mapping a model was trained under (its training set's crowd); files from
    before the mapping was recorded were trained under the paper's."""
    name = metadata.get("dataset_metadata", {}).get("config", {}).get("personality_space", personality.PAPER_SPACE.name)
    try:
        return personality.parameter_space(str(name))
    except personality.PersonalityError as err:
        raise ModelLoadError(f"model metadata: {err}") from err


def load_model(path: str | Path) -> tuple[BehaviourModel, dict[str, Any]]:
    """(model in eval mode, metadata) from a file written by `save_model`.

    Raises:
        ModelLoadError: missing, unreadable or corrupt file, another format version, or a
            config/weights mismatch with this build's features (NUM_RAYS, T_H).
    """
    path = Path(path)
    if not path.is_file():
        raise ModelLoadError(f"model file not found: {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many types for a damaged file
        raise ModelLoadError(f"model file {path} is corrupt or not a model file ({type(err).__name__})") from err
    if not isinstance(payload, dict) or not {"format_version", "config", "state_dict", "metadata_json"} <= payload.keys():
        raise ModelLoadError(f"model file {path} lacks the expected entries (not written by save_model)")
    if payload["format_version"] != MODEL_FILE_VERSION:
        raise ModelLoadError(
            f"model file {path} has format version {payload['format_version']}, expected {MODEL_FILE_VERSION}"
        )
    try:
        config = ModelConfig(**payload["config"])
    except (TypeError, ValueError) as err:
        raise ModelLoadError(f"model file {path} has an invalid config: {err}") from err
    if (config.num_rays, config.history_steps) != (NUM_RAYS, T_H):
        raise ModelLoadError(
            f"model file {path} was trained for num_rays={config.num_rays}, T_H={config.history_steps}; "
            f"this build uses num_rays={NUM_RAYS}, T_H={T_H}"
        )
    model = BehaviourModel(config)
    try:
        model.load_state_dict(payload["state_dict"])
    except (RuntimeError, KeyError, TypeError) as err:
        detail = " ".join(str(err).split())[:200] or type(err).__name__
        raise ModelLoadError(f"model file {path}: weights do not match its config ({detail})") from err
    try:
        metadata = json.loads(payload["metadata_json"])
    except (TypeError, ValueError) as err:
        raise ModelLoadError(f"model file {path} has unreadable metadata") from err
    model.eval()
    return model, metadata
