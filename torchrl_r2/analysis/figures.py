"""The paper's learning-curve figures from Trainer run directories.

The paper reports per-task curves (mean over seeds, shaded standard deviation)
and, per method, the mean and the median over tasks "with standard deviation
across seeds" (section ``sec:setup`` and the figures of ``sec:results``). Here:

1. Each run directory gives one curve: ``eval.jsonl``'s ``metric`` (the mean eval
   return by default) against env frames, labelled by its method (``model.method.name``
   of ``config.json`` by default), ``env.task`` and ``seed``.
2. Curves evaluated at different frames are aligned by **linear interpolation**
   (``numpy.interp``) onto a common grid of ``points`` evenly spaced frames, from
   the latest first evaluation to the **earliest last evaluation** of the curves
   being combined, so no curve is extrapolated (a shorter run shortens the plot).
3. Per task and method: mean and standard deviation over seeds at each grid frame.
4. Aggregate per method: for each seed, the mean (and the median) over tasks of
   that seed's runs; then the mean and the standard deviation of these per-seed
   aggregates across seeds. Seeds are matched by value; a seed that some task of
   the method lacks is left out of the aggregate (logged).

Standard deviations are population ones (``numpy.std``, ``ddof=0``).

Next to the curves go the final scores of the finished runs (``summary.json``):
the per-task score table of :mod:`torchrl_r2.analysis.scores` (``scores.md``,
``scores.csv``, ``runs.csv``; DMC scores are returns / 1000, Meta-World's success
rates) and the ``rliable`` aggregates of :mod:`torchrl_r2.analysis.aggregate` (IQM,
mean, median and optimality gap with stratified bootstrap intervals, performance
profiles: ``aggregates.md``, ``aggregates_<suite>.json``, ``intervals_<suite>.png``,
``profiles_<suite>.png``).

Run ``python -m torchrl_r2.analysis.figures SWEEP_DIR`` (or any folders of run
directories; ``--out DIR``, by default ``<first folder>/figures``) to write them all,
with ``DIR/tasks.png``, ``DIR/aggregate.png`` and the curves' numbers in ``DIR/curves.json``.
"""

from __future__ import annotations

import argparse
import json
import logging
from collections import defaultdict
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from torchrl_r2.analysis.runs import RunCurve, find_run_dirs, read_run_curve

__all__ = ["Band", "aggregate_curves", "common_grid", "task_curves", "main"]

log = logging.getLogger(__name__)


@dataclass
class Band:
    """A mean curve with its standard deviation on a frame grid.

    Attributes:
        frames (ndarray): ``(points,)`` grid frames.
        mean (ndarray): ``(points,)``.
        std (ndarray): ``(points,)`` population standard deviation.
        seeds (list[int]): The seeds averaged.
    """

    frames: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    seeds: list[int]

    def to_dict(self) -> dict:
        """JSON-ready lists."""
        return {
            "frames": self.frames.tolist(),
            "mean": self.mean.tolist(),
            "std": self.std.tolist(),
            "seeds": list(self.seeds),
        }


def common_grid(curves: list[RunCurve], points: int = 51) -> np.ndarray:
    """``points`` evenly spaced frames that every curve covers (no extrapolation).

    Args:
        curves (list of RunCurve): The curves to combine.
        points (int, optional): Grid size; a single point when all curves end where
            they start. Defaults to ``51``.

    Returns:
        ``(points,)`` frames from the latest first evaluation to the earliest last one.

    Examples:
        >>> a = RunCurve("m", "t", 0, np.array([0.0, 100.0]), np.zeros(2))
        >>> b = RunCurve("m", "t", 1, np.array([0.0, 60.0, 80.0]), np.zeros(3))
        >>> common_grid([a, b], points=5).tolist()
        [0.0, 20.0, 40.0, 60.0, 80.0]
    """
    if points < 1:
        raise ValueError(f"points must be >= 1, got {points}.")
    start = max(float(curve.frames[0]) for curve in curves)
    end = min(float(curve.frames[-1]) for curve in curves)
    if end < start:
        raise ValueError(
            f"the curves share no frame range: one ends at {end:g} frames before another starts at {start:g}."
        )
    return np.linspace(start, end, points if end > start else 1)


def _on_grid(curves: list[RunCurve], grid: np.ndarray) -> np.ndarray:
    """``(runs, points)`` values of each curve linearly interpolated at the grid frames."""
    return np.stack([np.interp(grid, curve.frames, curve.values) for curve in curves])


def _group(curves: list[RunCurve]) -> dict[str, dict[str, dict[int, RunCurve]]]:
    """``{method: {task: {seed: curve}}}``; two runs for one (method, task, seed) is an error."""
    groups: dict = defaultdict(lambda: defaultdict(dict))
    for curve in curves:
        same = groups[curve.method][curve.task].get(curve.seed)
        if same is not None:
            raise ValueError(
                f"two runs for method {curve.method!r}, task {curve.task!r}, seed {curve.seed}: "
                f"{same.path} and {curve.path}; keep one, or tell them apart with --method-key "
                "or --label."
            )
        groups[curve.method][curve.task][curve.seed] = curve
    return groups


def task_curves(curves: list[RunCurve], points: int = 51) -> dict[tuple[str, str], Band]:
    """Per ``(method, task)``: mean and standard deviation over seeds on a common grid.

    Args:
        curves (list of RunCurve): Runs of any methods and tasks.
        points (int, optional): Grid size per ``(method, task)``. Defaults to ``51``.

    Returns:
        ``{(method, task): Band}``.

    Examples:
        >>> frames = np.array([0.0, 10.0])
        >>> runs = [RunCurve("m", "t", s, frames, np.array([0.0, v])) for s, v in [(0, 2), (1, 4)]]
        >>> band = task_curves(runs, points=3)[("m", "t")]
        >>> band.frames.tolist(), band.mean.tolist(), band.std.tolist()
        ([0.0, 5.0, 10.0], [0.0, 1.5, 3.0], [0.0, 0.5, 1.0])
    """
    bands = {}
    for method, tasks in _group(curves).items():
        for task, by_seed in tasks.items():
            seeds = sorted(by_seed)
            runs = [by_seed[seed] for seed in seeds]
            grid = common_grid(runs, points)
            # (seeds, points)
            values = _on_grid(runs, grid)
            bands[(method, task)] = Band(grid, values.mean(0), values.std(0), seeds)
    return bands


def aggregate_curves(curves: list[RunCurve], points: int = 51) -> dict[str, dict]:
    """Per method: mean and median over tasks for each seed, then mean and std across seeds.

    Args:
        curves (list of RunCurve): Runs of any methods and tasks.
        points (int, optional): Grid size per method. Defaults to ``51``.

    Returns:
        ``{method: {"mean": Band, "median": Band, "tasks": list[str]}}``.

    Raises:
        ValueError: a method has no seed that all of its tasks ran.

    Examples:
        >>> def run(task, seed, value):
        ...     return RunCurve("m", task, seed, np.array([0.0, 10.0]), np.array([value, value]))
        >>> runs = [run("a", 0, 1.0), run("b", 0, 3.0), run("c", 0, 8.0), run("a", 1, 3.0),
        ...         run("b", 1, 5.0), run("c", 1, 4.0)]
        >>> result = aggregate_curves(runs, points=2)["m"]
        >>> result["mean"].mean.tolist(), result["mean"].std.tolist()
        ([4.0, 4.0], [0.0, 0.0])
        >>> result["median"].mean.tolist()  # seed 0: median(1, 3, 8) = 3; seed 1: 4
        [3.5, 3.5]
    """
    result = {}
    for method, tasks in _group(curves).items():
        seed_sets = [set(by_seed) for by_seed in tasks.values()]
        seeds = sorted(set.intersection(*seed_sets))
        left_out = sorted(set.union(*seed_sets) - set(seeds))
        if not seeds:
            raise ValueError(
                f"method {method!r}: no seed ran on every task; seeds per task: "
                f"{ {task: sorted(by_seed) for task, by_seed in tasks.items()} }."
            )
        if left_out:
            log.warning(
                "method %r: seeds %s are not on every task; left out of the aggregate",
                method,
                left_out,
            )
        names = sorted(tasks)
        runs = [tasks[task][seed] for seed in seeds for task in names]
        grid = common_grid(runs, points)
        # (seeds, tasks, points)
        values = _on_grid(runs, grid).reshape(len(seeds), len(names), -1)
        entry = {"tasks": names}
        for name, reduce in (("mean", np.mean), ("median", np.median)):
            # (seeds, points): the aggregate over tasks of each seed
            per_seed = reduce(values, axis=1)
            entry[name] = Band(grid, per_seed.mean(0), per_seed.std(0), seeds)
        result[method] = entry
    return result


def _colours(methods: list[str]) -> dict[str, tuple]:
    from matplotlib import colormaps

    palette = colormaps["tab10"]
    return {method: palette(index % 10) for index, method in enumerate(methods)}


def _draw(ax, band: Band, colour, label: str) -> None:
    ax.plot(band.frames, band.mean, color=colour, label=f"{label} ({len(band.seeds)} seeds)")
    ax.fill_between(band.frames, band.mean - band.std, band.mean + band.std, color=colour, alpha=0.2)
    ax.grid(alpha=0.3)
    ax.set_xlabel("environment frames")


def _axis_label(metric: str) -> str:
    return "eval return (mean of episodes)" if metric == "return_mean" else metric


def _save(fig, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _plot_tasks(bands: dict[tuple[str, str], Band], path: Path, metric: str) -> None:
    """One panel per task, one curve (mean +- std over seeds) per method."""
    import matplotlib.pyplot as plt

    tasks = sorted({task for _, task in bands})
    colours = _colours(sorted({method for method, _ in bands}))
    columns = min(4, len(tasks))
    rows = -(-len(tasks) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(4 * columns, 3 * rows), squeeze=False)
    for ax, task in zip(axes.flat, tasks):
        for method, colour in colours.items():
            if (method, task) in bands:
                _draw(ax, bands[(method, task)], colour, method)
        ax.set_title(task)
        ax.set_ylabel(_axis_label(metric))
        ax.legend(fontsize=7, loc="best")
    for ax in list(axes.flat)[len(tasks) :]:
        ax.axis("off")
    _save(fig, path)


def _plot_aggregate(aggregate: dict[str, dict], path: Path, metric: str) -> None:
    """Two panels, mean and median over tasks, one curve (mean +- std across seeds) per method."""
    import matplotlib.pyplot as plt

    colours = _colours(sorted(aggregate))
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, name in zip(axes, ("mean", "median")):
        for method, colour in colours.items():
            _draw(ax, aggregate[method][name], colour, method)
        counts = sorted({len(entry["tasks"]) for entry in aggregate.values()})
        ax.set_title(f"{name.capitalize()} over {'/'.join(map(str, counts))} tasks (std across seeds)")
        ax.set_ylabel(_axis_label(metric))
        ax.legend(fontsize=8, loc="best")
    _save(fig, path)


def _parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m torchrl_r2.analysis.figures",
        description="Per-task and aggregate (mean / median over tasks) learning curves from Trainer run directories.",
    )
    parser.add_argument("runs", nargs="+", help="run directories, or folders holding them at any depth")
    parser.add_argument("--out", default=None, help="output directory (default: <first runs folder>/figures)")
    parser.add_argument("--metric", default="return_mean", help="eval.jsonl entry to plot")
    parser.add_argument(
        "--method-key",
        action="append",
        default=None,
        help="dotted config.json entry naming the method (repeatable; default model.method.name)",
    )
    parser.add_argument("--label", action="append", default=[], metavar="METHOD=LABEL", help="rename a method")
    parser.add_argument("--points", type=int, default=51, help="grid points of the interpolated curves")
    parser.add_argument(
        "--reps", type=int, default=50_000, help="stratified bootstrap resamples of the aggregates' intervals"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the bootstrap resampling")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> dict:
    """Command line: write the curves (``tasks.png``, ``aggregate.png``, ``curves.json``), the scores and aggregates.

    The score table and the ``rliable`` aggregates are those of the finished runs
    (with ``summary.json``); see the module's docstring for the files.

    Args:
        argv (list of str, optional): Arguments (``--help`` lists them); ``None``
            reads ``sys.argv``.

    Returns:
        The dict written to ``curves.json``: ``{"metric", "tasks": {task: {method:
        band}}, "aggregate": {method: {"tasks", "mean": band, "median": band}},
        "runs", "unfinished", "scores", "aggregates"}`` with ``band = {"frames", "mean",
        "std", "seeds"}``; ``"unfinished"``: the run directories without ``summary.json``,
        ``"scores"``: the rows of the score table
        (:class:`~torchrl_r2.analysis.scores.TaskScore` as dicts), ``"aggregates"``: what
        :func:`~torchrl_r2.analysis.aggregate.write_aggregates` returned.
    """
    import matplotlib

    from torchrl_r2.analysis.aggregate import write_aggregates
    from torchrl_r2.analysis.scores import read_run_score, score_table, write_score_table

    matplotlib.use("Agg")
    args = _parse_args(argv)
    labels = {}
    for item in args.label:
        if "=" not in item:
            raise SystemExit(f"--label expects METHOD=LABEL, got {item!r}.")
        method, label = item.split("=", 1)
        labels[method] = label
    method_keys = tuple(args.method_key or ["model.method.name"])
    run_dirs = find_run_dirs(args.runs)
    curves = [read_run_curve(run, metric=args.metric, method_keys=method_keys, labels=labels) for run in run_dirs]
    scores = [read_run_score(run, method_keys=method_keys, labels=labels) for run in run_dirs]
    unfinished = [str(run) for run, score in zip(run_dirs, scores) if score is None]
    if unfinished:
        log.warning("%d runs have no summary.json yet (not scored): %s", len(unfinished), unfinished)
    scores = [score for score in scores if score is not None]
    log.info("%d runs: %s", len(curves), sorted({(c.method, c.task) for c in curves}))
    bands = task_curves(curves, args.points)
    aggregate = aggregate_curves(curves, args.points)
    out = Path(args.out) if args.out else Path(args.runs[0]) / "figures"
    out.mkdir(parents=True, exist_ok=True)
    _plot_tasks(bands, out / "tasks.png", args.metric)
    _plot_aggregate(aggregate, out / "aggregate.png", args.metric)
    summary = {
        "metric": args.metric,
        "tasks": {
            task: {method: band.to_dict() for (method, name), band in sorted(bands.items()) if name == task}
            for task in sorted({task for _, task in bands})
        },
        "aggregate": {
            method: {
                "tasks": entry["tasks"],
                "mean": entry["mean"].to_dict(),
                "median": entry["median"].to_dict(),
            }
            for method, entry in sorted(aggregate.items())
        },
        "runs": [curve.path for curve in curves],
        "unfinished": unfinished,
    }
    rows = score_table(scores)
    write_score_table(rows, scores, out)
    summary["scores"] = [asdict(row) for row in rows]
    summary["aggregates"] = write_aggregates(scores, out, reps=args.reps, seed=args.seed)
    (out / "curves.json").write_text(json.dumps(summary, indent=1))
    log.info("wrote the figures, scores.md / scores.csv and the aggregates to %s", out)
    return summary


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    main()
