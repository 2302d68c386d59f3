"""The evaluation's figures (matplotlib, Agg backend: files only, no display).

Every function takes plain arrays, writes one small PNG (100 dpi) and returns its path.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use('Agg')

import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from personality_estimator import personality  # noqa: E402

DPI = 100
CATEGORY_COLOURS = {'aggressive': 'tab:red', 'normal': 'tab:green', 'shy': 'tab:blue'}


@dataclass(frozen=True)
class Band:
    """One labelled curve over steps, with an optional shaded range (low..high)."""

    label: str
    steps: np.ndarray
    mean: np.ndarray
    low: np.ndarray | None = None
    high: np.ndarray | None = None


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _panel(ax: Axes, bands: Sequence[Band], ylabel: str) -> None:
    for band in bands:
        (line,) = ax.plot(band.steps, band.mean, label=band.label, linewidth=1.2)
        if band.low is not None and band.high is not None:
            ax.fill_between(band.steps, band.low, band.high, color=line.get_color(), alpha=0.15, linewidth=0)
    ax.set_xlabel('step')
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    if bands:
        ax.legend(fontsize=7)


def pe_be(pe: Sequence[Band], be: Sequence[Band], path: Path, title: str = '') -> Path:
    """PE (left) and BE (right) over time: means, with the per-human range shaded."""
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    _panel(axes[0], pe, 'PE (mean squared error)')
    _panel(axes[1], be, 'BE (nats)')
    if title:
        fig.suptitle(title, fontsize=9)
    return _save(fig, path)


def over_time(series: Sequence[Band], path: Path, ylabel: str, title: str = '') -> Path:
    """Curves over time in one panel."""
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    _panel(ax, series, ylabel)
    if title:
        ax.set_title(title, fontsize=9)
    return _save(fig, path)


def pen_scatter(stages: Sequence[tuple[str, np.ndarray, np.ndarray]], path: Path, title: str = '') -> Path:
    """Expected PEN (n, 3) of each stage, coloured by true category (n,), with the named
    categories' PEN as stars; one 3-D panel per (label, pen, category index) stage."""
    fig = plt.figure(figsize=(4.2 * len(stages), 4.0))
    truth = personality.category_grid()
    for i, (label, pen, category) in enumerate(stages):
        ax = fig.add_subplot(1, len(stages), i + 1, projection='3d')
        for c, name in enumerate(personality.CATEGORY_NAMES):
            colour = CATEGORY_COLOURS.get(name, 'k')
            rows = np.asarray(category) == c
            ax.scatter(*np.asarray(pen)[rows].T, s=8, color=colour, alpha=0.7, label=name)
            ax.scatter(*truth[c], s=160, marker='*', color=colour, edgecolors='k')
        ax.set_xlabel('P')
        ax.set_ylabel('E')
        ax.set_zlabel('N')
        ax.set_title(f'{label} ({len(pen)} believed)', fontsize=9)
        if i == 0:
            ax.legend(fontsize=7, loc='upper left')
    if title:
        fig.suptitle(title, fontsize=9)
    return _save(fig, path)


def proportions(steps: np.ndarray, shares: np.ndarray, names: Sequence[str], true_shares: np.ndarray,
                path: Path, title: str = '') -> Path:
    """Estimated category proportions (K, C) over time; the true shares dotted."""
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    for c, name in enumerate(names):
        colour = CATEGORY_COLOURS.get(name)
        ax.plot(steps, np.asarray(shares)[:, c], color=colour, label=name, linewidth=1.2)
        if c < len(true_shares):
            ax.axhline(true_shares[c], color=colour, linestyle=':', linewidth=1.0)
    ax.set_ylim(0.0, 1.0)
    ax.set_xlabel('step')
    ax.set_ylabel('estimated share of the tracked crowd')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    if title:
        ax.set_title(title, fontsize=9)
    return _save(fig, path)
