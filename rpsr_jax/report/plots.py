"""Learning curves: mean and 95 % CI band across seeds (docs/method.md#metrics).

Uses matplotlib's object API with the Agg canvas directly (no pyplot, no
global backend switch), so it works headless and inside notebooks alike.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from rpsr_jax.report import metrics

SMOOTH = metrics.LAST_K  # running-mean window of the plotted curves


def _stack(curves: list[np.ndarray]) -> np.ndarray:
    """[S, max_len] with NaN padding for seeds with fewer episodes."""
    out = np.full((len(curves), max(len(c) for c in curves)), np.nan)
    for i, c in enumerate(curves):
        out[i, : len(c)] = c
    return out


def curves_by_episode(returns: Mapping[int, np.ndarray], smooth: int = SMOOTH) -> tuple[np.ndarray, np.ndarray]:
    """x = episode number (1-based) and [S, E] smoothed returns (NaN padded)."""
    stacked = _stack([metrics.running_mean(r, smooth) for _, r in sorted(returns.items())])
    return np.arange(1, stacked.shape[1] + 1), stacked


def curves_by_steps(
    returns: Mapping[int, np.ndarray],
    env_steps: Mapping[int, np.ndarray],
    smooth: int = SMOOTH,
    points: int = 200,
) -> tuple[np.ndarray, np.ndarray]:
    """x = env steps on a common grid and [S, points] smoothed returns.

    Each seed's smoothed curve is linearly interpolated at the grid and is NaN
    outside the steps that seed has reached.
    """
    seeds = sorted(returns)
    lo = min(float(env_steps[s][0]) for s in seeds)
    hi = max(float(env_steps[s][-1]) for s in seeds)
    grid = np.linspace(lo, hi, points) if hi > lo else np.array([lo])
    out = np.full((len(seeds), grid.size), np.nan)
    for i, s in enumerate(seeds):
        x = np.asarray(env_steps[s], dtype=np.float64)
        y = metrics.running_mean(returns[s], smooth)
        inside = (grid >= x[0]) & (grid <= x[-1])
        out[i, inside] = np.interp(grid[inside], x, y)
    return grid, out


def _plot(x: np.ndarray, curves: np.ndarray, xlabel: str, title: str, path: Path, smooth: int) -> Path:
    fig = Figure(figsize=(6.4, 4.0), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for row in curves:
        ax.plot(x, row, color="0.6", lw=0.6, alpha=0.6)
    mean, lo, hi = metrics.band(curves)
    n = curves.shape[0]
    ax.plot(x, mean, color="C0", lw=1.8, label=f"mean of {n} seed{'s' if n != 1 else ''}")
    if n > 1:
        ax.fill_between(x, lo, hi, color="C0", alpha=0.25, lw=0, label="95 % CI (Student t)")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(f"return (running mean of {smooth} episodes)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    fig.tight_layout()
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    fig.savefig(tmp, format="png")
    os.replace(tmp, path)
    return path


def plot_learning_curves(
    returns: Mapping[int, np.ndarray],
    env_steps: Mapping[int, np.ndarray],
    out_dir: str | os.PathLike,
    title: str = "",
    smooth: int = SMOOTH,
) -> list[Path]:
    """Writes ``curves_episodes.png`` and ``curves_steps.png`` (atomically).

    Args:
      returns: seed -> [E_s] episode returns.
      env_steps: seed -> [E_s] cumulative env steps at each episode's end.
      out_dir: directory to write into.
      title: figure title (e.g. "cartpole / rpsr_dqn").
      smooth: running-mean window applied to each seed before averaging.

    Returns:
      The two paths written.
    """
    returns = {s: np.asarray(r, np.float64) for s, r in returns.items() if len(r)}
    if not returns:
        raise ValueError("no seed has a finished episode: nothing to plot")
    out = Path(out_dir)
    x, c = curves_by_episode(returns, smooth)
    p1 = _plot(x, c, "episode", title, out / "curves_episodes.png", smooth)
    x, c = curves_by_steps(returns, env_steps, smooth)
    p2 = _plot(x, c, "environment steps", title, out / "curves_steps.png", smooth)
    return [p1, p2]


__all__ = ["curves_by_episode", "curves_by_steps", "plot_learning_curves"]
