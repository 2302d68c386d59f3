"""The behaviour model's training set: the samples' arrays, one per field (TRAINING_SET_FIELDS),
as written and read on disk (.npz, versioned), checked field by field when loaded. It is made by
crowd_tools.dataset and read by train.py and crowd_tools.calibrate.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import DatasetError
from .features import NEIGHBOUR_CHANNELS, STATE_SIZE, Features
from .units import MAX_NEIGHBOURS, NUM_RAYS, T_H

TRAINING_SET_VERSION = 1
HEADING_FROM_GOAL = 0        # heading_source: intended heading points at the known goal
HEADING_ESTIMATED = 1        # heading_source: estimated from the person's own track
HEADING_SOURCE_NAMES = {HEADING_FROM_GOAL: "goal", HEADING_ESTIMATED: "estimated"}

# name -> (dtype, shape after the sample axis S)
TRAINING_SET_FIELDS: dict[str, tuple[type, tuple[int, ...]]] = {
    "state": (np.float32, (STATE_SIZE,)),
    "rays": (np.float32, (NUM_RAYS,)),
    "neighbours": (np.float32, (MAX_NEIGHBOURS, T_H, NEIGHBOUR_CHANNELS)),
    "neighbour_mask": (np.float32, (MAX_NEIGHBOURS,)),
    "facing_yaw": (np.float32, ()),
    "phi": (np.float32, (3,)),
    "target_velocity_ego": (np.float32, (2,)),
    "episode": (np.int64, ()),
    "heading_source": (np.int8, ()),
}


@dataclass(frozen=True)
class TrainingSet:
    """S samples of model inputs (see `features.Features`), personality and ORCA target.

    File: one `.npz` holding every field of TRAINING_SET_FIELDS, plus `format_version`
    (int64 scalar, TRAINING_SET_VERSION) and `metadata_json` (str scalar: generator version,
    seed, scenario mix, counts, ...).
    """

    state: np.ndarray
    rays: np.ndarray
    neighbours: np.ndarray
    neighbour_mask: np.ndarray
    facing_yaw: np.ndarray
    phi: np.ndarray                  # (S, 3) PEN of the subject
    target_velocity_ego: np.ndarray  # (S, 2) m/s, ORCA's velocity in the subject's ego frame
    episode: np.ndarray              # (S,) episode id (the validation split unit)
    heading_source: np.ndarray       # (S,) HEADING_FROM_GOAL or HEADING_ESTIMATED
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.validate()

    def __len__(self) -> int:
        return int(self.state.shape[0])

    @property
    def features(self) -> Features:
        return Features(self.state, self.rays, self.neighbours, self.neighbour_mask, self.facing_yaw)

    @staticmethod
    def from_features(
        features: Features,
        phi: np.ndarray,
        target_velocity_ego: np.ndarray,
        episode: np.ndarray,
        heading_source: np.ndarray,
        metadata: dict[str, Any] | None = None,
    ) -> TrainingSet:
        """Build (and validate) a set from Features and the per-sample labels, casting dtypes."""
        arrays = dataclasses.asdict(features) | {
            "phi": phi, "target_velocity_ego": target_velocity_ego, "episode": episode, "heading_source": heading_source,
        }
        cast: dict[str, Any] = {name: np.asarray(arrays[name]).astype(dtype, copy=False) for name, (dtype, _) in TRAINING_SET_FIELDS.items()}
        return TrainingSet(**cast, metadata=dict(metadata or {}))

    @staticmethod
    def concatenate(parts: Sequence[TrainingSet], metadata: dict[str, Any]) -> TrainingSet:
        """One set from several (episode ids must already be distinct across parts)."""
        if not parts:
            raise DatasetError("concatenate needs at least one TrainingSet")
        arrays = {name: np.concatenate([getattr(p, name) for p in parts]) for name in TRAINING_SET_FIELDS}
        return TrainingSet(**arrays, metadata=dict(metadata))

    def validate(self) -> None:
        """Raise DatasetError unless every field has its dtype, shape and a valid value."""
        count = len(self.state) if getattr(self.state, "ndim", 0) else -1
        for name, (dtype, shape) in TRAINING_SET_FIELDS.items():
            array = getattr(self, name)
            if not isinstance(array, np.ndarray) or array.dtype != dtype or array.shape != (count, *shape):
                got = f"{array.dtype} {array.shape}" if isinstance(array, np.ndarray) else type(array).__name__
                raise DatasetError(f"training set field {name!r} must be {np.dtype(dtype)} (S={count}, {shape}), got {got}")
            if array.dtype.kind == "f" and not np.all(np.isfinite(array)):
                raise DatasetError(f"training set field {name!r} holds non-finite values")
        if not np.all(np.isin(self.heading_source, list(HEADING_SOURCE_NAMES))):
            raise DatasetError(f"heading_source values must be in {sorted(HEADING_SOURCE_NAMES)}")
        try:
            json.dumps(self.metadata)
        except (TypeError, ValueError) as err:
            raise DatasetError(f"training set metadata is not JSON-serialisable: {err}") from err

    @property
    def own_speed(self) -> bool:
        """Whether the inputs keep the own speed (the generator's `own_speed`; sets without it: no)."""
        return bool(self.metadata.get("config", {}).get("own_speed", False))

    def data_hash(self) -> str:
        """SHA-256 over every array (field order, raw bytes): identifies the training data."""
        digest = hashlib.sha256()
        for name in TRAINING_SET_FIELDS:
            digest.update(np.ascontiguousarray(getattr(self, name)).tobytes())
        return digest.hexdigest()

    def save(self, path: str | Path) -> None:
        arrays = {name: getattr(self, name) for name in TRAINING_SET_FIELDS}
        with open(path, "wb") as stream:      # an open file keeps numpy from appending ".npz"
            np.savez_compressed(
                stream, **arrays, format_version=np.int64(TRAINING_SET_VERSION),
                metadata_json=np.str_(json.dumps(self.metadata, sort_keys=True)),
            )

    @staticmethod
    def load(path: str | Path) -> TrainingSet:
        """Read and validate a file written by `save`.

        Raises:
            DatasetError: missing or corrupt file, another format version, a missing or
                malformed field.
        """
        path = Path(path)
        if not path.is_file():
            raise DatasetError(f"training set not found: {path}")
        try:
            with np.load(path, allow_pickle=False) as data:
                contents = {name: data[name] for name in data.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:
            raise DatasetError(f"training set {path} is corrupt or not an .npz file ({type(err).__name__})") from err
        if "format_version" not in contents:
            raise DatasetError(f"training set {path} has no format_version (not written by TrainingSet.save)")
        version = int(contents["format_version"])
        if version != TRAINING_SET_VERSION:
            raise DatasetError(f"training set {path} has format version {version}, expected {TRAINING_SET_VERSION}")
        missing = [name for name in (*TRAINING_SET_FIELDS, "metadata_json") if name not in contents]
        if missing:
            raise DatasetError(f"training set {path} lacks fields: {', '.join(missing)}")
        try:
            metadata = json.loads(str(contents["metadata_json"]))
        except ValueError as err:
            raise DatasetError(f"training set {path} has unreadable metadata_json") from err
        return TrainingSet(**{name: contents[name] for name in TRAINING_SET_FIELDS}, metadata=metadata)
