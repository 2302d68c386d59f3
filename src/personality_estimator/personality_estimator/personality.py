"""Eysenck PEN personalities and the ORCA parameters that express them (Guy et al., SCA 2011).

The PEN <-> ORCA table lives here and nowhere else. A parameter vector is normalised as
x = (params - DEFAULT) / SCALE (order ND, MN, PH, R, S) and PEN = A_PEN @ x. Parameters for
a requested PEN come from the pseudo-inverse, clipped to the study's box; the PEN that the
clipped parameters express is kept beside the requested one.

Every simulated person walks with the parameters of its PEN (pseudo-inverse, clipped), so
its behaviour is a function of its personality alone: what the estimator infers is what
the crowd expresses. The named categories are the PEN of Guy et al.'s named parameter sets.

Prior (settled): PEN = A_PEN @ x of parameters x uniform in the study box, kept when the
pseudo-inverse of that PEN lies in the box too (38 % of proposals), so every prior sample is
a valid agent whose expressed PEN equals its requested PEN. The M representative
personalities are a k-means quantisation of that distribution.

Two `ParameterSpace`s share A_PEN: "paper" (the study's box, preferred speeds 1.2-2.2 m/s; the
simulation default, and what the module-level functions use) and "walkers" (preferred speed,
planning horizon and radius re-fitted to real pedestrians: 0.5-2.1 m/s, 1-5 s, 0.3-0.6 m). A
model records the space it was trained in.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .units import BODY_RADIUS_M

PARAMETER_NAMES = ("neighbor_dist_m", "max_neighbors", "time_horizon_s", "radius_m", "preferred_speed_mps")
DEFAULT_PARAMETERS = np.array([15.0, 10.0, 30.0, 0.8, 1.4])
PARAMETER_SCALES = np.array([13.5, 49.5, 14.5, 0.85, 0.5])
# Study ranges inferred from the scales (half of round ranges); the radius never goes below the
# body, and the horizon reaches 32 s so that the aggressive category (31.6 s) lies inside.
PARAMETER_MIN = np.array([3.0, 1.0, 1.0, max(0.3, BODY_RADIUS_M), 1.2])
PARAMETER_MAX = np.array([30.0, 100.0, 32.0, 2.0, 2.2])
# Real walkers: three axes re-fitted to how people walk, each box 2 scales wide around its
# default (the paper's width in normalised units, so the prior's PEN spread is the paper's), and
# the default is the average walker ("normal"), as Guy et al. set personality relative to their
# crowd's default agent:
# - preferred speed: adults walk freely at about 1.3 m/s, most between 0.5 and 2.1 m/s;
# - planning (time) horizon: people react to a collision a few seconds ahead (the interaction
#   energy of Karamouzas, Skinner and Guy, PRL 2014, falls off beyond about 3 s), not 30 s:
#   ORCA agents with the paper's horizons slow for anyone within d_H, real walkers do not;
# - radius: a body (0.3 m) and a little space, up to 0.6 m; pairs walk 0.6-0.8 m apart.
# Neighbour distance and count keep the paper's numbers.
WALKER_DEFAULTS = {"time_horizon_s": 3.0, "radius_m": 0.45, "preferred_speed_mps": 1.3}
WALKER_HALF_RANGES = {"time_horizon_s": 2.0, "radius_m": 0.15, "preferred_speed_mps": 0.8}

A_PEN = np.array([
    # ND     MN     PH     R      S
    [0.00, 0.08, 0.08, -0.32, 0.63],    # P
    [-0.02, 0.13, 0.08, -0.22, 1.06],   # E
    [0.03, -0.01, -0.03, 0.39, -0.37],  # N
])
A_PEN_PINV = np.linalg.pinv(A_PEN)

CATEGORY_PARAMETERS = {
    "aggressive": np.array([15.0, 20.0, 31.0, 0.6, 1.55]),
    "normal": DEFAULT_PARAMETERS.copy(),
    "shy": np.array([15.0, 7.0, 30.0, 1.1, 1.25]),
}
CATEGORY_NAMES = tuple(CATEGORY_PARAMETERS)


class PersonalityError(ValueError):
    """A personality or parameter set that cannot be mapped."""


@dataclass(frozen=True)
class Expression:
    """What a requested personality becomes once it is walked with ORCA."""

    pen_requested: np.ndarray   # (3,)
    pen_expressed: np.ndarray   # (3,) A_PEN @ x(clipped parameters)
    parameters: np.ndarray      # (5,) clipped, ND MN PH R S in SI units (MN continuous)
    clipped: tuple[str, ...]    # names of the parameters that hit the study box

    @property
    def max_neighbors(self) -> int:
        """ORCA needs an integer neighbour count; rounding moves PEN by at most 0.0013."""
        return max(1, int(round(float(self.parameters[1]))))


@dataclass(frozen=True)
class ParameterSpace:
    """One PEN <-> ORCA mapping: x = (params - default) / scales, PEN = A_PEN @ x, in a box."""

    name: str
    default: np.ndarray    # (5,) SI units, PARAMETER_NAMES order
    scales: np.ndarray     # (5,)
    minimum: np.ndarray    # (5,) the box
    maximum: np.ndarray    # (5,)

    def parameters_to_pen(self, parameters: np.ndarray) -> np.ndarray:
        """PEN (..., 3) of parameter vectors (..., 5) in SI units (ND m, MN, PH s, R m, S m/s)."""
        x = (np.asarray(parameters, dtype=float) - self.default) / self.scales
        pen: np.ndarray = x @ A_PEN.T
        return pen

    def pen_to_parameters(self, pen: np.ndarray) -> np.ndarray:
        """Unclipped minimum-norm parameters (..., 5) whose PEN is exactly `pen` (..., 3)."""
        pen = np.asarray(pen, dtype=float)
        if pen.shape[-1] != 3 or not np.all(np.isfinite(pen)):
            raise PersonalityError(f"a PEN must be finite with 3 components, got {pen!r}")
        parameters: np.ndarray = self.default + (pen @ A_PEN_PINV.T) * self.scales
        return parameters

    def express(self, pen: np.ndarray) -> Expression:
        """Parameters for one requested PEN, clipped to the box, with the PEN they express."""
        raw = self.pen_to_parameters(pen)
        clipped = np.clip(raw, self.minimum, self.maximum)
        names = tuple(n for n, a, b in zip(PARAMETER_NAMES, raw, clipped) if a != b)
        return Expression(np.asarray(pen, dtype=float).copy(), self.parameters_to_pen(clipped), clipped, names)

    def sample_prior_pen(self, count: int, rng: np.random.Generator) -> np.ndarray:
        """`count` personalities (count, 3): in-box parameters whose PEN maps back in-box."""
        out = np.zeros((0, 3))
        while len(out) < count:
            pen = self.parameters_to_pen(rng.uniform(self.minimum, self.maximum, size=(3 * (count - len(out)) + 8, 5)))
            raw = self.pen_to_parameters(pen)
            out = np.concatenate([out, pen[np.all((raw >= self.minimum) & (raw <= self.maximum), axis=1)]])
        return out[:count]

    def representative_grid(self, num_personalities: int, seed: int = 0, num_samples: int = 20000) -> np.ndarray:
        """(M, 3) k-means quantisation of the prior's PEN distribution, sorted for stable indices."""
        if num_personalities < 1:
            raise PersonalityError(f"num_personalities must be >= 1, got {num_personalities}")
        rng = np.random.default_rng(seed)
        samples = self.sample_prior_pen(num_samples, rng)
        from scipy.cluster.vq import kmeans2  # here: the PEN table is imported by tooling that never clusters

        centres: np.ndarray
        centres, _ = kmeans2(samples, num_personalities, minit="++", seed=rng, iter=50)
        order = np.lexsort(centres.T[::-1])
        return centres[order]


def _walker_space() -> ParameterSpace:
    default, scales = DEFAULT_PARAMETERS.copy(), PARAMETER_SCALES.copy()
    minimum, maximum = PARAMETER_MIN.copy(), PARAMETER_MAX.copy()
    for name, value in WALKER_DEFAULTS.items():
        i, half = PARAMETER_NAMES.index(name), WALKER_HALF_RANGES[name]
        default[i], scales[i], minimum[i], maximum[i] = value, half, value - half, value + half
    return ParameterSpace("walkers", default, scales, minimum, maximum)


PAPER_SPACE = ParameterSpace("paper", DEFAULT_PARAMETERS, PARAMETER_SCALES, PARAMETER_MIN, PARAMETER_MAX)
WALKER_SPACE = _walker_space()
PARAMETER_SPACES = {space.name: space for space in (PAPER_SPACE, WALKER_SPACE)}


def parameter_space(name: str) -> ParameterSpace:
    """The mapping named `name` ("paper": the study's box, the simulation default; "walkers")."""
    if name not in PARAMETER_SPACES:
        raise PersonalityError(f"unknown personality space {name!r}; known: {', '.join(PARAMETER_SPACES)}")
    return PARAMETER_SPACES[name]


def parameters_to_pen(parameters: np.ndarray) -> np.ndarray:
    """PEN (..., 3) of parameter vectors (..., 5) under the paper's mapping."""
    return PAPER_SPACE.parameters_to_pen(parameters)


def pen_to_parameters(pen: np.ndarray) -> np.ndarray:
    """Unclipped minimum-norm parameters (..., 5) under the paper's mapping."""
    return PAPER_SPACE.pen_to_parameters(pen)


def express(pen: np.ndarray) -> Expression:
    """Parameters for one requested PEN under the paper's mapping, clipped to its box."""
    return PAPER_SPACE.express(pen)


def sample_prior_pen(count: int, rng: np.random.Generator) -> np.ndarray:
    """`count` personalities (count, 3) from the paper's prior."""
    return PAPER_SPACE.sample_prior_pen(count, rng)


def category_pen(name: str) -> np.ndarray:
    """PEN of a named category ("aggressive", "normal", "shy")."""
    if name not in CATEGORY_PARAMETERS:
        raise PersonalityError(f"unknown category {name!r}; known: {', '.join(CATEGORY_NAMES)}")
    return parameters_to_pen(CATEGORY_PARAMETERS[name])


def category_grid() -> np.ndarray:
    """(3, 3) PEN of the named categories, in CATEGORY_NAMES order."""
    return np.stack([category_pen(n) for n in CATEGORY_NAMES])


def classify(pen: np.ndarray) -> np.ndarray:
    """Index into CATEGORY_NAMES of the category nearest to each PEN (..., 3)."""
    d = np.linalg.norm(np.asarray(pen, dtype=float)[..., None, :] - category_grid(), axis=-1)
    nearest: np.ndarray = np.argmin(d, axis=-1)
    return nearest


def representative_grid(num_personalities: int, seed: int = 0, num_samples: int = 20000) -> np.ndarray:
    """(M, 3) k-means quantisation of the paper's prior."""
    return PAPER_SPACE.representative_grid(num_personalities, seed, num_samples)
