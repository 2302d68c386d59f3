"""Errors of the personality_estimator package: one base class, one subclass per concern."""

from __future__ import annotations


class EstimatorError(Exception):
    """Base class of every error this package raises on purpose."""


class ConfigError(EstimatorError, ValueError):
    """A configuration value out of its valid range (raised at construction)."""


class FeatureError(EstimatorError):
    """World arrays that cannot be turned into model inputs (shape, range, non-finite)."""


class ModelLoadError(EstimatorError):
    """A model file that is missing, corrupt or does not match this build."""


class DatasetError(EstimatorError):
    """A training-set file that is missing, corrupt, of another version or inconsistent."""


class TrackError(EstimatorError):
    """An update that the track bookkeeping refuses (duplicate ids, time going backwards)."""
