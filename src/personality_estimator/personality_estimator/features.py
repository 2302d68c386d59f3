"""Inputs of the behaviour model (s_i, o_i) from world arrays, in each subject's ego frame.

Ego frame of agent i: origin at i's current position, x axis along i's facing direction,
which is the direction of its current velocity, or its intended heading when it moves
slower than `MIN_FACING_SPEED_MPS`. The model reads and writes velocities in that frame;
`to_world` turns them back into the map frame.

Units: everything in SI (m, m/s) except the rays, which are ranges divided by d_H in [0, 1].

s_i = own direction of motion (2), directions of the own steps over the last T_H steps,
      oldest first (T_H x 2), intended heading (2): unit vectors, zero where the person
      stood. No speed enters s_i or o_i: the speed a person walks at is the clearest
      expression of its personality, so the model must take it from phi, not from the
      person's own recent speed (which would leave the belief nothing to learn from).
      With `own_speed` (models of walkers with inertia, whose next velocity depends on the
      current one) the first two parts keep their lengths: the own velocity (m/s) and steps
      (m); personality then shows in what the velocity relaxes toward.
o_i = rays (NUM_RAYS) and the histories of up to MAX_NEIGHBOURS nearest agents within d_H
      (nearest first): for each of the last T_H steps (the last one is now) the neighbour's
      position relative to i's *current* position and the neighbour's own velocity at that
      step (finite differences of the position history), in i's ego frame, plus a mask.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypeVar

import numpy as np
import torch

from .errors import FeatureError
from .units import D_H_M, DT_S, MAX_NEIGHBOURS, NUM_RAYS, T_H

MIN_FACING_SPEED_MPS = 0.05     # below this speed the velocity direction is noise
MIN_HEADING_TRAVEL_M = 0.1      # net travel over the track below which it gives no heading
STATE_SIZE = 2 + 2 * T_H + 2
NEIGHBOUR_CHANNELS = 4          # relative position (2), the neighbour's velocity (2)

ArrayT = TypeVar("ArrayT", np.ndarray, torch.Tensor)


@dataclass(frozen=True)
class Features:
    """Model inputs for B subjects (float32 numpy arrays, ego frame of each subject)."""

    state: np.ndarray            # (B, STATE_SIZE)
    rays: np.ndarray             # (B, NUM_RAYS) range / d_H in [0, 1]
    neighbours: np.ndarray       # (B, MAX_NEIGHBOURS, T_H, 4) rel. position m, neighbour velocity m/s
    neighbour_mask: np.ndarray   # (B, MAX_NEIGHBOURS) 1.0 where a neighbour is present
    facing_yaw: np.ndarray       # (B,) rad, map frame: the ego frame's x axis

    def __len__(self) -> int:
        return int(self.state.shape[0])


def facing_yaw(velocities: np.ndarray, headings: np.ndarray) -> np.ndarray:
    """Facing yaw (A,) in rad: velocity direction, or the heading when nearly standing.

    Callers cast each subject's rays along this yaw before `build_features`.
    """
    velocities = np.asarray(velocities, dtype=float)
    headings = np.asarray(headings, dtype=float)
    moving = np.linalg.norm(velocities, axis=-1) >= MIN_FACING_SPEED_MPS
    direction = np.where(moving[..., None], velocities, headings)
    return np.arctan2(direction[..., 1], direction[..., 0])


def estimate_heading(track: np.ndarray, fallback: np.ndarray | None = None) -> np.ndarray:
    """Intended heading unit vector(s) (..., 2) from a recent track (T_H+1, ..., 2) in m.

    The heading is the direction of the net travel over the track, which smooths out the
    short swerves of collision avoidance. A person who travelled less than
    `MIN_HEADING_TRAVEL_M` (standing, turning on the spot) gets `fallback` (..., 2), e.g. the
    facing direction or the previous heading; without one, the map's +x axis.
    """
    track = np.asarray(track, dtype=float)
    if track.ndim < 2 or track.shape[0] < 2 or track.shape[-1] != 2:
        raise FeatureError(f"track must be (steps >= 2, ..., 2), got shape {track.shape}")
    travel = track[-1] - track[0]
    length = np.linalg.norm(travel, axis=-1, keepdims=True)
    if fallback is None:
        fallback = np.broadcast_to(np.array([1.0, 0.0]), travel.shape)
    fallback = np.asarray(fallback, dtype=float)
    fallback = fallback / np.maximum(np.linalg.norm(fallback, axis=-1, keepdims=True), 1e-12)
    with np.errstate(invalid="ignore", divide="ignore"):
        estimated = travel / length
    return np.where(length >= MIN_HEADING_TRAVEL_M, estimated, fallback)


def to_world(v_ego: ArrayT, yaw: ArrayT) -> ArrayT:
    """Rotate ego-frame vectors (..., 2) into the map frame; `yaw` broadcasts against (...).

    Works on numpy arrays and torch tensors alike (the planner rotates model outputs).
    """
    return _rotate(v_ego, yaw)


def to_ego(v_world: ArrayT, yaw: ArrayT) -> ArrayT:
    """Rotate map-frame vectors (..., 2) into the ego frame of facing `yaw` (...)."""
    return _rotate(v_world, -yaw)


def _rotate(v: ArrayT, angle: ArrayT) -> ArrayT:
    if isinstance(v, torch.Tensor):
        angle_t = torch.as_tensor(angle, dtype=v.dtype, device=v.device)
        c, s = torch.cos(angle_t), torch.sin(angle_t)
        return torch.stack((c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]), dim=-1)
    c, s = np.cos(angle), np.sin(angle)
    return np.stack((c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]), axis=-1)


def build_features(
    positions_hist: np.ndarray,
    velocities: np.ndarray,
    headings: np.ndarray,
    subjects: np.ndarray,
    rays: np.ndarray,
    observable: np.ndarray | None = None,
    own_speed: bool = False,
) -> Features:
    """Model inputs of `subjects` (B,) from the world arrays of A agents (robot included).

    Args:
        positions_hist: (T_H+1, A, 2) m, map frame, oldest first, the last row is now. A
            track shorter than that is padded by repeating its first position.
        velocities: (A, 2) m/s, current velocities (own velocity and facing).
        headings: (A, 2) intended heading unit vectors, map frame.
        subjects: (B,) agent indices to build inputs for.
        rays: (B, NUM_RAYS) ranges in m, cast along `facing_yaw` of each subject.
        observable: (A,) bool; only these agents may be neighbours (the robot's-eye view).
            None: every agent.
        own_speed: the state keeps the own velocity and steps with their lengths (the
            model's `ModelConfig.own_speed`); otherwise their directions only.

    Raises:
        FeatureError: on a bad shape, an index out of range or a non-finite input.
    """
    positions_hist = np.asarray(positions_hist, dtype=float)
    velocities = np.asarray(velocities, dtype=float)
    headings = np.asarray(headings, dtype=float)
    subjects = np.asarray(subjects)
    rays = np.asarray(rays, dtype=float)
    num_agents = _check_inputs(positions_hist, velocities, headings, subjects, rays, observable)
    num_subjects = len(subjects)

    headings = headings / np.maximum(np.linalg.norm(headings, axis=-1, keepdims=True), 1e-12)
    yaw = facing_yaw(velocities[subjects], headings[subjects])             # (B,)
    cos, sin = np.cos(yaw), np.sin(yaw)

    def ego(v: np.ndarray) -> np.ndarray:
        # v (B, ..., 2) in the map frame -> each subject's ego frame; yaw indexes axis 0.
        shape = (num_subjects,) + (1,) * (v.ndim - 2)
        c, s = cos.reshape(shape), sin.reshape(shape)
        return np.stack((c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1]), axis=-1)

    steps = np.diff(positions_hist, axis=0)                                # (T_H, A, 2) m/step
    own_steps = ego(steps[:, subjects].transpose(1, 0, 2))                # (B, T_H, 2) m
    own_motion = ego(velocities[subjects])                                 # (B, 2) m/s
    if not own_speed:
        own_steps = _directions(own_steps, MIN_FACING_SPEED_MPS * DT_S)
        own_motion = _directions(own_motion, MIN_FACING_SPEED_MPS)
    state = np.concatenate([own_motion, own_steps.reshape(num_subjects, -1), ego(headings[subjects])], axis=1)

    now = positions_hist[-1]
    distance = np.linalg.norm(now[subjects][:, None, :] - now[None, :, :], axis=-1)   # (B, A)
    eligible = distance <= D_H_M
    eligible[np.arange(num_subjects), subjects] = False
    if observable is not None:
        eligible &= np.asarray(observable, dtype=bool)[None, :]
    distance = np.where(eligible, distance, np.inf)
    count = min(MAX_NEIGHBOURS, num_agents)
    nearest = np.argsort(distance, axis=1, kind="stable")[:, :count]      # (B, K)
    present = np.isfinite(np.take_along_axis(distance, nearest, axis=1))   # (B, K)

    history = positions_hist[1:]                                           # (T_H, A, 2)
    velocity_hist = steps / DT_S                                           # (T_H, A, 2)
    rel_position = history[:, nearest] - now[subjects][None, :, None, :]    # (T_H, B, K, 2)
    neighbour_velocity = velocity_hist[:, nearest]                         # (T_H, B, K, 2)
    block = np.concatenate([ego(rel_position.transpose(1, 2, 0, 3)), ego(neighbour_velocity.transpose(1, 2, 0, 3))], -1)
    block = np.where(present[:, :, None, None], block, 0.0)

    neighbours = np.zeros((num_subjects, MAX_NEIGHBOURS, T_H, NEIGHBOUR_CHANNELS), dtype=np.float32)
    neighbours[:, :count] = block
    mask = np.zeros((num_subjects, MAX_NEIGHBOURS), dtype=np.float32)
    mask[:, :count] = present
    return Features(
        state=state.astype(np.float32),
        rays=np.clip(rays / D_H_M, 0.0, 1.0).astype(np.float32),
        neighbours=neighbours,
        neighbour_mask=mask,
        facing_yaw=yaw.astype(np.float32),
    )


def _directions(vectors: np.ndarray, min_length: float) -> np.ndarray:
    """Unit vectors (..., 2) of `vectors`, zero where shorter than `min_length`."""
    length = np.linalg.norm(vectors, axis=-1, keepdims=True)
    return np.where(length >= min_length, vectors / np.maximum(length, 1e-12), 0.0)


def _check_inputs(
    positions_hist: np.ndarray,
    velocities: np.ndarray,
    headings: np.ndarray,
    subjects: np.ndarray,
    rays: np.ndarray,
    observable: np.ndarray | None,
) -> int:
    if positions_hist.ndim != 3 or positions_hist.shape[0] != T_H + 1 or positions_hist.shape[2] != 2:
        raise FeatureError(f"positions_hist must be (T_H+1={T_H + 1}, A, 2), got {positions_hist.shape}")
    num_agents = positions_hist.shape[1]
    for name, array in (("velocities", velocities), ("headings", headings)):
        if array.shape != (num_agents, 2):
            raise FeatureError(f"{name} must be (A={num_agents}, 2), got {array.shape}")
    if subjects.ndim != 1 or not np.issubdtype(subjects.dtype, np.integer):
        raise FeatureError(f"subjects must be a 1-D integer array, got {subjects.dtype} {subjects.shape}")
    if len(subjects) and (subjects.min() < 0 or subjects.max() >= num_agents):
        raise FeatureError(f"subjects must index 0..{num_agents - 1}, got {subjects.tolist()}")
    if rays.shape != (len(subjects), NUM_RAYS):
        raise FeatureError(f"rays must be (B={len(subjects)}, NUM_RAYS={NUM_RAYS}), got {rays.shape}")
    if observable is not None and np.shape(observable) != (num_agents,):
        raise FeatureError(f"observable must be (A={num_agents},), got {np.shape(observable)}")
    for name, array in (("positions_hist", positions_hist), ("velocities", velocities), ("headings", headings)):
        if not np.all(np.isfinite(array)):
            raise FeatureError(f"{name} holds non-finite values")
    if np.any(np.isnan(rays)):
        raise FeatureError("rays hold NaN")
    if np.any(np.linalg.norm(headings[subjects], axis=-1) < 1e-9):
        raise FeatureError("a subject's heading is the zero vector")
    return int(num_agents)
