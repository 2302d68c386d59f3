"""The behaviour model's pieces as the planner batches them (torch).

`BehaviourModel.encode` runs the neighbour GRU and pools inside; the planner needs the
per-neighbour pair codes themselves (a human-human pair code is reused across candidate
worlds) and pools them with the model's own `fuse_codes`, and the head and NN_f split so the phi_hat pass, the M scoring passes and the
Jacobian passes share one latent term and one ray term per subject. `ModelOps` composes
the model's own submodules in the order of `encode`, `intermediate_all` and `final`, and
checks at construction, on random inputs, that it reproduces them: a model whose internals
no longer match the split encoder falls back to `model.encode` (no code reuse,
`split_encoder` False); a head or filter that no longer matches raises PlannerError.

Shapes: S subjects, K neighbour slots, H hidden size, M personalities.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import nn
from personality_estimator.features import NEIGHBOUR_CHANNELS, STATE_SIZE
from personality_estimator.model import BehaviourModel, Encoding
from personality_estimator.units import MAX_NEIGHBOURS, NUM_RAYS, T_H

from .errors import PlannerError

JACOBIAN_STEP = 1e-2      # PEN units: finite-difference step of d mu / d phi (the net is piecewise linear)
SELF_CHECK_TOLERANCE = 1e-4


class HeadTerms(NamedTuple):
    """Per-subject pieces shared by every head pass."""

    latent_term: torch.Tensor    # (S, h) first head layer's latent part
    ray_term: torch.Tensor       # (S, f) NN_f's ray part
    mu: torch.Tensor             # (S, 2) final velocity at phi_hat, ego frame m/s


def run_fresh(layers: nn.Sequential, x: torch.Tensor) -> torch.Tensor:
    """`layers(x)` for an `x` the caller owns: ReLUs run in place (the scoring tensors are large,
    and an out-of-place ReLU there costs half as much as the matrix products)."""
    for layer in layers:
        if isinstance(layer, nn.ReLU):
            x = x.relu_()
        elif isinstance(layer, nn.Linear):
            x = nn.functional.linear(x, layer.weight, layer.bias)
        else:
            x = layer(x)
    return x


class ModelOps:
    """Split encoder, shared-term heads, all-M predictions and Jacobians in phi."""

    def __init__(self, model: BehaviourModel, grid: torch.Tensor) -> None:
        if model.config.own_speed:
            raise PlannerError("the planner's rollout builds speed-free features; a model trained with own_speed "
                               "(the walkers' model) serves the estimator, not the planner")
        self.model = model.eval()
        self.grid = grid.float()
        scale = model.config.phi_scale
        with torch.inference_mode():
            self.grid_term = model.head_phi(grid.float() * scale)                            # (M, h)
            self.basis_term = model.head_phi(torch.eye(3) * (JACOBIAN_STEP * scale))         # (3, h), head_phi is linear
            generator = torch.Generator().manual_seed(0)
            self._check_heads(generator)
            self.split_encoder = self._encoder_matches(generator)

    # ---- encoder -----------------------------------------------------------------------------
    def pair_codes(self, sequences: torch.Tensor) -> torch.Tensor:
        """GRU code (P, H) of neighbour histories (P, T_H, 4)."""
        hidden_size = self.model.config.neighbour_hidden
        if len(sequences) == 0:
            return sequences.new_zeros(0, hidden_size)
        _, last = self.model.neighbour_rnn(sequences / self.model.neighbour_scale)
        codes: torch.Tensor = last[0]
        return codes

    def encode(self, state: torch.Tensor, rays: torch.Tensor, codes: torch.Tensor, mask: torch.Tensor) -> Encoding:
        """`BehaviourModel.encode` with the pair codes (S, K, H) given (zero where mask (S, K) is 0)."""
        model = self.model
        return model.fuse_codes(model.state_encoder(state / model.state_scale), model.encode_rays(rays), codes, mask)

    # ---- heads -------------------------------------------------------------------------------
    def heads(self, encoding: Encoding, phi_term: torch.Tensor) -> HeadTerms:
        """The shared terms and the final velocity at phi (phi_term (S, h) = head_phi(phi * scale))."""
        latent_term = self.model.head_latent(encoding.latent)
        ray_term = self.model.filter_rays(encoding.ray_code)
        return HeadTerms(latent_term, ray_term, self.final(ray_term, run_fresh(self.model.head_rest, latent_term + phi_term)))

    def final(self, ray_term: torch.Tensor, mu_hat: torch.Tensor) -> torch.Tensor:
        """NN_f with its ray term given; ray_term (S, f) or (S, 1, f) against mu_hat (S, 2) or (S, M, 2)."""
        model, scale = self.model, self.model.config.speed_scale_mps
        correction = run_fresh(model.filter_rest, ray_term + model.filter_action(mu_hat / scale))
        return mu_hat + correction * scale

    def predict_all(self, terms: HeadTerms) -> torch.Tensor:
        """Final velocity (S, M, 2), ego frame, for every personality of the grid."""
        mu_hat = run_fresh(self.model.head_rest, terms.latent_term[:, None] + self.grid_term[None])
        return self.final(terms.ray_term[:, None], mu_hat)

    def jacobian(self, terms: HeadTerms, phi_term: torch.Tensor) -> torch.Tensor:
        """d mu / d phi (S, 2, 3) at phi_hat by forward differences (3 head passes instead of M)."""
        pre = (terms.latent_term + phi_term)[:, None] + self.basis_term[None]              # (S, 3, h)
        moved = self.final(terms.ray_term[:, None], run_fresh(self.model.head_rest, pre))   # (S, 3, 2)
        return ((moved - terms.mu[:, None]) / JACOBIAN_STEP).transpose(1, 2)

    # ---- self-checks -------------------------------------------------------------------------
    def _random_inputs(self, generator: torch.Generator, count: int = 16) -> tuple[torch.Tensor, ...]:
        state = torch.randn(count, STATE_SIZE, generator=generator)
        rays = torch.rand(count, NUM_RAYS, generator=generator)
        neighbours = torch.randn(count, MAX_NEIGHBOURS, T_H, NEIGHBOUR_CHANNELS, generator=generator)
        mask = (torch.rand(count, MAX_NEIGHBOURS, generator=generator) < 0.5).float()
        mask[0] = 0.0                                   # a subject without neighbours
        return state, rays, neighbours * mask[..., None, None], mask

    def _encoder_matches(self, generator: torch.Generator) -> bool:
        state, rays, neighbours, mask = self._random_inputs(generator)
        reference = self.model.encode(state, rays, neighbours, mask)
        codes = self.pair_codes(neighbours.reshape(-1, T_H, NEIGHBOUR_CHANNELS)).reshape(*mask.shape, -1)
        split = self.encode(state, rays, codes * mask[..., None], mask)
        return bool(torch.allclose(split.latent, reference.latent, atol=SELF_CHECK_TOLERANCE)
                    and torch.allclose(split.ray_code, reference.ray_code, atol=SELF_CHECK_TOLERANCE))

    def _check_heads(self, generator: torch.Generator) -> None:
        state, rays, neighbours, mask = self._random_inputs(generator)
        encoding = self.model.encode(state, rays, neighbours, mask)
        phi = torch.randn(len(state), 3, generator=generator) * 0.3
        terms = self.heads(encoding, self.model.head_phi(phi * self.model.config.phi_scale))
        reference = self.model.final(encoding.ray_code, self.model.intermediate(encoding.latent, phi))
        reference_all = self.model.final(encoding.ray_code, self.model.intermediate_all(encoding.latent, self.grid))
        if not (torch.allclose(terms.mu, reference, atol=SELF_CHECK_TOLERANCE)
                and torch.allclose(self.predict_all(terms), reference_all, atol=SELF_CHECK_TOLERANCE)):
            raise PlannerError("the behaviour model's head or NN_f no longer matches the planner's split of them "
                               "(model.py changed: update active_planner.model_ops)")
