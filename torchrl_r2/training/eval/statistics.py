"""Statistics of evaluation episodes: mean, sample std and standard error, the test against random, the last line."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["THRESHOLD_STDERRS", "final_return_line", "return_statistics", "verdict"]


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


#: The final return must clear random's mean by this many of random's standard errors.
THRESHOLD_STDERRS = 3.0


def verdict(final: dict, random: dict) -> dict:
    """Whether the final return is above the random policy's: the test the run's last line reports.

    The policy has learned when its final mean return is above the random policy's
    mean by :data:`THRESHOLD_STDERRS` of the random mean's standard errors. ``z`` is
    the difference in combined standard errors,
    ``(final - random) / sqrt(se_final^2 + se_random^2)`` (``inf`` or ``-inf`` when
    both are zero and the means differ).

    Args:
        final (dict): Statistics of the final evaluation (:func:`return_statistics`).
        random (dict): The same for the uniform random policy.

    Returns:
        ``{"learned": bool, "threshold": float, "z": float}``.

    Examples:
        >>> result = verdict(return_statistics([150.0, 170.0]), return_statistics([80.0, 100.0, 120.0]))
        >>> result["learned"], round(result["threshold"], 2), round(result["z"], 3)  # 100 + 3 * 20 / sqrt(3)
        (True, 134.64, 3.928)
    """
    threshold = random["return_mean"] + THRESHOLD_STDERRS * random["return_stderr"]
    difference = final["return_mean"] - random["return_mean"]
    spread = math.hypot(final["return_stderr"], random["return_stderr"])
    z = difference / spread if spread > 0 else math.copysign(math.inf, difference) if difference else 0.0
    return {"learned": final["return_mean"] > threshold, "threshold": threshold, "z": z}


def final_return_line(final: dict, random: dict | None = None) -> str:
    """The run's result in one line that says what to conclude.

    Without a random baseline: ``final return A +- s (n)``, the mean, sample std
    (``ddof=1``) and episodes. With one, the line starts with the :func:`verdict`
    (``learned:`` or ``not above random yet``), gives both means with their standard
    errors, ``z`` and the threshold, and when the policy has not learned, the likely
    reason and where to look.

    Args:
        final (dict): Statistics of the final evaluation (``"return_mean"``,
            ``"return_std"``, ``"return_stderr"``, ``"episodes"``).
        random (dict, optional): The same for the uniform random policy.
            Defaults to ``None``.

    Examples:
        >>> final_return_line(return_statistics([200.0, 260.0]))
        'final return 230.0 +- 42.4 (2)'
        >>> random = return_statistics([80.0, 100.0, 120.0])
        >>> print(final_return_line(return_statistics([150.0, 170.0]), random))  # doctest: +NORMALIZE_WHITESPACE
        learned: final return 160.0 (se 10.0, 2 episodes) vs random 100.0 (se 11.5, 3 episodes), z 3.9,
        above the threshold 134.6 (random + 3 se)
        >>> print(final_return_line(return_statistics([70.0, 72.0]), random))  # doctest: +NORMALIZE_WHITESPACE
        not above random yet: final return 71.0 (se 1.0, 2 episodes) vs random 100.0 (se 11.5, 3 episodes), z -2.5,
        below the threshold 134.6 (random + 3 se); below random's mean: the evaluated policy (the actor's mode)
        is still about a fixed action, as before the actor learns. See curve.png; a longer run (train.steps) helps.
    """
    if random is None:
        return f"final return {final['return_mean']:.1f} +- {final['return_std']:.1f} ({final['episodes']})"
    result = verdict(final, random)

    def part(stats: dict) -> str:
        return f"{stats['return_mean']:.1f} (se {stats['return_stderr']:.1f}, {stats['episodes']} episodes)"

    numbers = (
        f"final return {part(final)} vs random {part(random)}, z {result['z']:.1f}, "
        f"{'above' if result['learned'] else 'below'} the threshold {result['threshold']:.1f} "
        f"(random + {THRESHOLD_STDERRS:g} se)"
    )
    if result["learned"]:
        return f"learned: {numbers}"
    if final["return_mean"] < random["return_mean"]:
        reason = (
            "below random's mean: the evaluated policy (the actor's mode) is still about a fixed action, "
            "as before the actor learns."
        )
    else:
        reason = (
            "above random's mean, but not by 3 of its standard errors: the actor has started to learn, "
            "or the difference is chance."
        )
    return f"not above random yet: {numbers}; {reason} See curve.png; a longer run (train.steps) helps."
