"""The humans' motion models beside ORCA: the learned behaviour model (the paper's main experiments)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from personality_estimator.estimator import SHIPPED_MODEL
from personality_estimator.features import build_features, facing_yaw, to_world
from personality_estimator.model import BehaviourModel, load_model

from .simulation import MotionModel, OrcaMotion, SimConfig, Simulation


class LearnedMotion:
    """Each human moves by NN_f(NN_F(s, o, phi_true)) with Gaussian noise on NN_F's heading.

    The noise (sigma = `heading_noise_rad`) mimics the model's own error; it lives only here,
    in the simulator, never in the estimator's or the planner's predictions.
    """

    name = "learned"

    def __init__(self, model: BehaviourModel, heading_noise_rad: float, seed: int) -> None:
        self.model = model.eval()
        self.heading_noise_rad = heading_noise_rad
        self.rng = np.random.default_rng([seed, 0x1EA4])  # its own stream: ORCA runs keep theirs

    def human_velocities(self, sim: Simulation, pref_velocities: np.ndarray) -> np.ndarray:
        n = sim.num_humans
        subjects = np.arange(n)
        headings = sim.goal_headings()
        yaw = facing_yaw(sim.velocities[subjects], headings[subjects])
        features = build_features(sim.history, sim.velocities, headings, subjects, sim.agent_rays(subjects, yaw),
                                  own_speed=self.model.config.own_speed)
        phi = torch.as_tensor(np.array([h.expression.pen_expressed for h in sim.humans]), dtype=torch.float32)
        angle = torch.as_tensor(self.rng.normal(0.0, self.heading_noise_rad, n), dtype=torch.float32) \
            if self.heading_noise_rad > 0 else torch.zeros(n)
        with torch.inference_mode():
            encoding = self.model.encode_features(features)
            mu_hat = self.model.intermediate(encoding.latent, phi)
            c, s = torch.cos(angle), torch.sin(angle)
            noisy = torch.stack([c * mu_hat[:, 0] - s * mu_hat[:, 1], s * mu_hat[:, 0] + c * mu_hat[:, 1]], dim=1)
            mu = self.model.final(encoding.ray_code, noisy).double().numpy()
        velocities = to_world(mu, features.facing_yaw.astype(float))
        # A person never walks faster than the ORCA limit its personality gives.
        limit = sim.orca_agents.max_speed_mps[:n]
        speed = np.linalg.norm(velocities, axis=1)
        limited: np.ndarray = velocities * np.minimum(1.0, limit / np.maximum(speed, 1e-9))[:, None]
        return limited


def make_motion_model(config: SimConfig, model_path: str = "") -> MotionModel:
    """The motion model `config.motion_model` names ('learned' loads `model_path` or the shipped model)."""
    if config.motion_model == "orca":
        return OrcaMotion()
    model, _ = load_model(Path(model_path) if model_path else SHIPPED_MODEL)
    return LearnedMotion(model, config.heading_noise_rad, config.seed)
