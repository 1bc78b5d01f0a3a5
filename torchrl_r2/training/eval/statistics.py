"""Statistics of evaluation episodes: mean, sample std and standard error, and the run's one-line result."""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["final_return_line", "return_statistics"]


def return_statistics(returns: Sequence[float]) -> dict:
    """Mean, sample standard deviation and standard error of episode returns.

    The standard deviation is the sample one (``ddof=1``, Bessel's correction) and
    the standard error of the mean is ``std / sqrt(n)``. Neither is defined for a
    single episode: both are ``0.0`` then. Computed in float64.

    Args:
        returns (sequence of float): One return per episode, at least one.

    Returns:
        ``{"episodes": int, "return_mean": float, "return_std": float,
        "return_stderr": float, "returns": list[float]}``.

    Raises:
        ValueError: no returns.

    Examples:
        >>> stats = return_statistics([1.0, 2.0, 3.0, 6.0])
        >>> stats["episodes"], stats["return_mean"], round(stats["return_std"], 4), round(stats["return_stderr"], 4)
        (4, 3.0, 2.1602, 1.0801)
    """
    values = np.asarray(returns, dtype=np.float64)
    if values.size == 0:
        raise ValueError("return_statistics needs at least one episode return; got none.")
    std = float(values.std(ddof=1)) if values.size > 1 else 0.0
    return {
        "episodes": int(values.size),
        "return_mean": float(values.mean()),
        "return_std": std,
        "return_stderr": std / math.sqrt(values.size),
        "returns": [float(value) for value in values],
    }


def final_return_line(final: dict, random: dict | None = None) -> str:
    """The run's result in one line: ``final return A +- s (n) vs random B +- s (n)``.

    ``A`` and ``B`` are mean returns, ``s`` the sample standard deviations
    (``ddof=1``) and ``n`` the episodes, as :func:`return_statistics` gives them;
    the ``vs random`` part is left out without a random baseline.

    Args:
        final (dict): Statistics of the final evaluation (``"return_mean"``,
            ``"return_std"``, ``"episodes"``).
        random (dict, optional): The same for the uniform random policy.
            Defaults to ``None``.

    Examples:
        >>> final_return_line(return_statistics([200.0, 260.0]), return_statistics([100.0, 120.0, 80.0]))
        'final return 230.0 +- 42.4 (2) vs random 100.0 +- 20.0 (3)'
    """
    def part(stats: dict) -> str:
        return f"{stats['return_mean']:.1f} +- {stats['return_std']:.1f} ({stats['episodes']})"

    line = f"final return {part(final)}"
    return line if random is None else f"{line} vs random {part(random)}"
