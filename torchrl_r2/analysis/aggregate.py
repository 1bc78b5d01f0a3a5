"""Aggregate metrics of normalised final scores with ``rliable``: IQM, mean, median, optimality gap, profiles.

Agarwal et al. (2021, "Deep RL at the edge of the statistical precipice") ask for
aggregates across tasks with interval estimates rather than point estimates. This
module computes them with the authors' library, ``rliable`` (the ``analysis`` extra),
from the normalised scores of :mod:`torchrl_r2.analysis.scores` (DMC and DMC-Subtle:
final return / 1000; Meta-World: final success rate), one suite at a time:

* the **IQM** (the mean of the middle 50% of all run-task scores), the **mean** and the
  **median** (of the per-task mean scores) and the **optimality gap** (how far the
  scores fall short of 1, with scores above 1 counted as 1), each with a 95%
  **stratified bootstrap** confidence interval: runs are resampled with replacement
  within each task (``rliable.library.get_interval_estimates``, percentile method);
* the **performance profile**: the fraction of runs whose score exceeds each threshold
  ``tau`` in ``[0, 1]``, with its stratified bootstrap band
  (``rliable.library.score_distributions``).

A method's score matrix is ``(runs, tasks)``: the tasks every method of the suite ran,
and the method's seeds that ran on all of them (others are left out, logged). rliable
1.2.0 draws its bootstrap samples from NumPy's global generator (its ``random_state``
is not used by ``StratifiedBootstrap``), so :func:`interval_estimates` seeds that one
and restores it afterwards: the same scores and ``seed`` give the same intervals.
"""

from __future__ import annotations

import contextlib
import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from torchrl_r2.analysis.scores import RunScore

__all__ = [
    "METRICS",
    "ScoreMatrix",
    "interval_estimates",
    "performance_profiles",
    "score_matrices",
    "write_aggregates",
]

log = logging.getLogger(__name__)

#: The aggregate metrics, in the order of the tables and figures.
METRICS = ("iqm", "mean", "median", "optimality_gap")
_TITLES = {"iqm": "IQM", "mean": "Mean", "median": "Median", "optimality_gap": "Optimality gap"}


@dataclass
class ScoreMatrix:
    """The normalised final scores of one method on one suite.

    Attributes:
        scores (ndarray): ``(runs, tasks)``, row ``i`` the seed ``seeds[i]``.
        tasks (list[str]): The columns.
        seeds (list[int]): The rows.
    """

    scores: np.ndarray
    tasks: list[str]
    seeds: list[int]


def score_matrices(runs: list[RunScore]) -> dict[str, dict[str, ScoreMatrix]]:
    """Group normalised run scores into rliable's ``(runs, tasks)`` matrices, per suite and method.

    Args:
        runs (list of RunScore): Finished runs; those without a normalised score
            (suites other than DMC, DMC-Subtle and Meta-World) are left out.

    Returns:
        ``{suite: {method: ScoreMatrix}}``, over the tasks that every method of the suite
        ran, each method's rows the seeds it ran on all of them.

    Raises:
        ValueError: the methods of a suite share no task, or a method has no seed that
            ran on all of them (the message names the suite and the method).

    Examples:
        >>> runs = [RunScore(m, t, s, "dmc", "final_eval_return", v, v / 1000, 10, "")
        ...         for m, t, s, v in [("a", "x", 0, 100.0), ("a", "x", 1, 300.0), ("a", "y", 0, 500.0),
        ...                            ("a", "y", 1, 700.0), ("b", "x", 0, 900.0), ("b", "z", 0, 1.0)]]
        >>> matrix = score_matrices(runs)["dmc"]["a"]  # only task x is common to both methods
        >>> matrix.tasks, matrix.seeds, matrix.scores.tolist()
        (['x'], [0, 1], [[0.1], [0.3]])
    """
    by_suite: dict[str, dict[str, dict[str, dict[int, float]]]] = {}
    for run in runs:
        if run.score is not None:
            method = by_suite.setdefault(run.suite, {}).setdefault(run.method, {})
            method.setdefault(run.task, {})[run.seed] = run.score
    result: dict[str, dict[str, ScoreMatrix]] = {}
    for suite, methods in sorted(by_suite.items()):
        tasks = sorted(set.intersection(*(set(by_task) for by_task in methods.values())))
        if not tasks:
            raise ValueError(
                f"suite {suite!r}: its methods share no task ({ {m: sorted(t) for m, t in methods.items()} }); "
                "aggregate runs of the same tasks."
            )
        left_out = sorted(set().union(*methods.values()) - set(tasks))
        if left_out:
            log.warning("suite %r: tasks %s are not run by every method; left out of the aggregates", suite, left_out)
        result[suite] = {}
        for method, by_task in sorted(methods.items()):
            seeds = sorted(set.intersection(*(set(by_task[task]) for task in tasks)))
            if not seeds:
                raise ValueError(f"suite {suite!r}, method {method!r}: no seed ran on all of {tasks}.")
            result[suite][method] = ScoreMatrix(
                np.array([[by_task[task][seed] for task in tasks] for seed in seeds]), tasks, seeds
            )
    return result


@contextlib.contextmanager
def _global_numpy_seed(seed: int):
    """Seed NumPy's global generator (the one rliable 1.2.0 draws from), then restore it."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def _metrics(scores: np.ndarray) -> np.ndarray:
    from rliable import metrics

    return np.array(
        [
            metrics.aggregate_iqm(scores),
            metrics.aggregate_mean(scores),
            metrics.aggregate_median(scores),
            metrics.aggregate_optimality_gap(scores),
        ]
    )


def interval_estimates(
    matrices: dict[str, ScoreMatrix], *, reps: int = 50_000, confidence: float = 0.95, seed: int = 0
) -> dict[str, dict[str, dict[str, float]]]:
    """IQM, mean, median and optimality gap of each method with stratified bootstrap confidence intervals.

    Args:
        matrices (dict): ``{method: ScoreMatrix}`` of one suite (:func:`score_matrices`).
        reps (int, optional): Bootstrap resamples. Defaults to ``50_000`` (rliable's).
        confidence (float, optional): Interval coverage. Defaults to ``0.95``.
        seed (int, optional): Seeds the resampling. Defaults to ``0``.

    Returns:
        ``{method: {metric: {"value", "low", "high"}}}`` for the metrics of :data:`METRICS`.

    Examples:
        >>> matrix = ScoreMatrix(np.array([[0.2, 0.4], [0.6, 0.8]]), ["x", "y"], [0, 1])
        >>> result = interval_estimates({"m": matrix}, reps=200)["m"]
        >>> round(result["mean"]["value"], 3), round(result["optimality_gap"]["value"], 3)
        (0.5, 0.5)
        >>> result["iqm"]["low"] <= result["iqm"]["value"] <= result["iqm"]["high"]
        True
    """
    from rliable import library

    if reps < 1 or not 0 < confidence < 1:
        raise ValueError(f"reps must be >= 1 and confidence in (0, 1); got reps={reps}, confidence={confidence}.")
    with _global_numpy_seed(seed):
        points, intervals = library.get_interval_estimates(
            {method: matrix.scores for method, matrix in matrices.items()},
            _metrics,
            reps=reps,
            confidence_interval_size=confidence,
        )
    return {
        method: {
            name: {
                "value": float(points[method][i]),
                "low": float(intervals[method][0, i]),
                "high": float(intervals[method][1, i]),
            }
            for i, name in enumerate(METRICS)
        }
        for method in matrices
    }


def performance_profiles(
    matrices: dict[str, ScoreMatrix], *, taus: np.ndarray | None = None, reps: int = 2000, seed: int = 0
) -> dict[str, dict[str, list[float]]]:
    """Fraction of runs with a normalised score above each threshold, with stratified bootstrap bands.

    Args:
        matrices (dict): ``{method: ScoreMatrix}`` of one suite.
        taus (ndarray, optional): The thresholds. Defaults to 101 points in ``[0, 1]``.
        reps (int, optional): Bootstrap resamples. Defaults to ``2000`` (rliable's for profiles).
        seed (int, optional): Seeds the resampling. Defaults to ``0``.

    Returns:
        ``{method: {"tau", "fraction", "low", "high"}}`` (lists as long as ``taus``).

    Examples:
        >>> matrix = ScoreMatrix(np.array([[0.2, 0.4], [0.6, 0.8]]), ["x", "y"], [0, 1])
        >>> profile = performance_profiles({"m": matrix}, taus=np.array([0.0, 0.5, 1.0]), reps=50)["m"]
        >>> profile["fraction"]
        [1.0, 0.5, 0.0]
    """
    from rliable import library

    taus = np.linspace(0.0, 1.0, 101) if taus is None else np.asarray(taus, dtype=np.float64)
    with _global_numpy_seed(seed):
        points, intervals = library.get_interval_estimates(
            {method: matrix.scores for method, matrix in matrices.items()},
            lambda scores: library.score_distributions(scores, taus),
            reps=reps,
        )
    return {
        method: {
            "tau": taus.tolist(),
            "fraction": points[method].tolist(),
            "low": intervals[method][0].tolist(),
            "high": intervals[method][1].tolist(),
        }
        for method in matrices
    }


def _plot_intervals(estimates: dict, suite: str, path: Path) -> None:
    import matplotlib.pyplot as plt
    from rliable import plot_utils

    methods = sorted(estimates)
    points = {m: np.array([estimates[m][name]["value"] for name in METRICS]) for m in methods}
    intervals = {
        m: np.array([[estimates[m][name][bound] for name in METRICS] for bound in ("low", "high")]) for m in methods
    }
    fig, _ = plot_utils.plot_interval_estimates(
        points,
        intervals,
        metric_names=[_TITLES[name] for name in METRICS],
        algorithms=methods,
        xlabel=f"{suite}: normalised score (95% stratified bootstrap CI)",
    )
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)


def _plot_profiles(profiles: dict, suite: str, path: Path) -> None:
    import matplotlib.pyplot as plt
    from rliable import plot_utils

    methods = sorted(profiles)
    taus = np.array(profiles[methods[0]]["tau"])
    fig, ax = plt.subplots(figsize=(6, 4))
    plot_utils.plot_performance_profiles(
        {m: np.array(profiles[m]["fraction"]) for m in methods},
        taus,
        performance_profile_cis={m: np.array([profiles[m]["low"], profiles[m]["high"]]) for m in methods},
        ax=ax,
        xlabel=r"normalised score ($\tau$)",
        ylabel=r"fraction of runs with score $> \tau$",
    )
    ax.set_title(f"{suite}: performance profiles")
    ax.legend(methods, loc="best", fontsize=8)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)


def _markdown(suite: str, matrices: dict[str, ScoreMatrix], estimates: dict) -> str:
    tasks = next(iter(matrices.values())).tasks
    lines = [
        f"### {suite}: aggregates of normalised scores over {len(tasks)} tasks (95% stratified bootstrap CI)",
        "",
        "| method | runs | " + " | ".join(_TITLES[name] for name in METRICS) + " |",
        "| --- | --- |" + " --- |" * len(METRICS),
    ]
    for method in sorted(estimates):
        cells = [
            f"{e['value']:.3f} [{e['low']:.3f}, {e['high']:.3f}]" for e in (estimates[method][name] for name in METRICS)
        ]
        lines.append(f"| {method} | {matrices[method].scores.size} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _require_rliable() -> None:
    try:
        import rliable  # noqa: F401
    except ImportError as error:
        raise ImportError(
            "the aggregate metrics need rliable, which is not installed: pip install 'torchrl-r2[analysis]' "
            "(rliable==1.2.0, arch==7.2.0, pandas==2.3.3)."
        ) from error


def write_aggregates(runs: list[RunScore], out: str | Path, *, reps: int = 50_000, seed: int = 0) -> dict:
    """Compute the aggregates and profiles of every suite with normalised scores, and write them.

    Per suite: ``aggregates_<suite>.json`` (the matrices, :func:`interval_estimates` and
    :func:`performance_profiles`), ``intervals_<suite>.png`` and ``profiles_<suite>.png``;
    all suites' tables go to ``aggregates.md``.

    Args:
        runs (list of RunScore): Finished runs.
        out (str or Path): The output directory (created).
        reps (int, optional): Bootstrap resamples of the intervals (the profiles use
            ``min(reps, 2000)``). Defaults to ``50_000``.
        seed (int, optional): Seeds the resampling. Defaults to ``0``.

    Returns:
        ``{suite: {"tasks", "runs", "bootstrap", "estimates", "profiles"}}`` as written to the
        JSON files (empty when no run has a normalised score).

    Raises:
        ImportError: rliable is not installed (the ``analysis`` extra) and some run has a
            normalised score.

    Examples:
        >>> import tempfile
        >>> runs = [RunScore("m", task, seed, "metaworld", "final_eval_success_rate", rate, rate, 10, "")
        ...         for task, seed, rate in [("reach-v3", 0, 1.0), ("reach-v3", 1, 0.5), ("push-v3", 0, 0.0),
        ...                                  ("push-v3", 1, 0.5)]]
        >>> with tempfile.TemporaryDirectory() as out:
        ...     result = write_aggregates(runs, out, reps=100)
        ...     sorted(p.name for p in Path(out).iterdir())
        ['aggregates.md', 'aggregates_metaworld.json', 'intervals_metaworld.png', 'profiles_metaworld.png']
        >>> result["metaworld"]["tasks"], result["metaworld"]["estimates"]["m"]["mean"]["value"]
        (['push-v3', 'reach-v3'], 0.5)
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    result, sections = {}, []
    by_suite = score_matrices(runs)
    if by_suite:
        _require_rliable()
    for suite, matrices in by_suite.items():
        estimates = interval_estimates(matrices, reps=reps, seed=seed)
        profiles = performance_profiles(matrices, reps=min(reps, 2000), seed=seed)
        result[suite] = {
            "tasks": next(iter(matrices.values())).tasks,
            "runs": {m: {"seeds": x.seeds, "scores": x.scores.tolist()} for m, x in matrices.items()},
            "bootstrap": {"reps": reps, "confidence": 0.95, "seed": seed, "method": "percentile"},
            "estimates": estimates,
            "profiles": profiles,
        }
        (out / f"aggregates_{suite}.json").write_text(json.dumps(result[suite], indent=1))
        _plot_intervals(estimates, suite, out / f"intervals_{suite}.png")
        _plot_profiles(profiles, suite, out / f"profiles_{suite}.png")
        sections.append(_markdown(suite, matrices, estimates))
    if not result:
        log.warning("no run has a normalised score (DMC, DMC-Subtle, Meta-World): no aggregates written")
    (out / "aggregates.md").write_text("\n".join(sections))
    return result
