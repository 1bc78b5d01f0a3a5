"""Final scores of finished runs and the per-task score table (markdown and CSV).

A finished run's score is its final evaluation in ``summary.json``
(:meth:`~torchrl_r2.training.Trainer.run`), ``final_eval_episodes`` fresh episodes after
the last frame:

* DMC and DMC-Subtle: the mean episode return, in ``[0, 1000]``; its **normalised score**
  is ``return / 1000``.
* Meta-World: the success rate (the fraction of episodes that succeed at any step),
  already in ``[0, 1]``: it is the normalised score too.
* Other suites (Atari, Crafter, Memory Maze): the mean return, with no normalised score
  (their aggregates across tasks need per-task baselines this module does not hold).

:func:`score_table` gives, per task and method, the mean and the standard deviation
(population, ``ddof=0``, as the figures' bands) of the run scores across seeds;
:func:`write_score_table` writes it as ``scores.md`` and ``scores.csv``, and every run as
``runs.csv``. A run without ``summary.json`` (still training, or stopped) is not scored;
:func:`read_run_score` returns ``None`` for it.
"""

from __future__ import annotations

import csv
import json
from collections import defaultdict
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from torchrl_r2.analysis.runs import run_identity

__all__ = [
    "NORMALISED",
    "RunScore",
    "TaskScore",
    "markdown_table",
    "read_run_score",
    "score_table",
    "write_score_table",
]

_SUMMARY = "summary.json"

#: Suite name -> (the ``summary.json`` entry that scores a run, its divisor to a normalised score).
NORMALISED: dict[str, tuple[str, float]] = {
    "dmc": ("final_eval_return", 1000.0),
    "dmc_subtle": ("final_eval_return", 1000.0),
    "metaworld": ("final_eval_success_rate", 1.0),
}


@dataclass
class RunScore:
    """One finished run's final score.

    Attributes:
        method (str): Its label (``model.method.name`` by default).
        task (str): ``env.task``.
        seed (int): ``seed``.
        suite (str): The task's suite (:func:`torchrl_r2.envs.suite_of`), ``""`` for a
            task no suite claims.
        metric (str): The ``summary.json`` entry read (``"final_eval_return"``,
            ``"final_eval_success_rate"``).
        value (float): That entry.
        score (float or None): The normalised score (see the module), ``None`` when the
            suite has none.
        frames (int): The frames the run trained.
        path (str): The run directory.
    """

    method: str
    task: str
    seed: int
    suite: str
    metric: str
    value: float
    score: float | None
    frames: int
    path: str


@dataclass
class TaskScore:
    """The runs of one method on one task, across seeds.

    Attributes:
        suite, task, method (str): What was run.
        metric (str): The ``summary.json`` entry averaged.
        seeds (list[int]): The seeds, sorted.
        mean, std (float): Of the runs' values (population std, ``ddof=0``).
        score_mean (float or None): Mean normalised score.
    """

    suite: str
    task: str
    method: str
    metric: str
    seeds: list[int]
    mean: float
    std: float
    score_mean: float | None


def _suite_name(task: str) -> str:
    from torchrl_r2.envs import suite_of

    try:
        return suite_of(task).name
    except ValueError:
        return ""


def read_run_score(
    run_dir: str | Path,
    *,
    method_keys: tuple[str, ...] = ("model.method.name",),
    labels: dict[str, str] | None = None,
) -> RunScore | None:
    """Read a run directory's final score from its ``summary.json``.

    Args:
        run_dir (str or Path): With ``config.json`` (and ``summary.json`` once finished).
        method_keys (tuple of str, optional): Dotted ``config.json`` entries whose values,
            joined by ``"/"``, name the method. Defaults to ``("model.method.name",)``.
        labels (dict, optional): Renames methods.

    Returns:
        The run's :class:`RunScore`, or ``None`` when it has no ``summary.json``.

    Raises:
        KeyError: ``summary.json`` lacks the suite's entry (the message names it).

    Examples:
        >>> import json, tempfile
        >>> from pathlib import Path
        >>> run = Path(tempfile.mkdtemp())
        >>> config = {"model": {"method": {"name": "r2dreamer"}}, "env": {"task": "walker_walk"}, "seed": 3}
        >>> _ = (run / "config.json").write_text(json.dumps(config))
        >>> read_run_score(run) is None
        True
        >>> _ = (run / "summary.json").write_text(json.dumps({"frames": 500, "final_eval_return": 640.0}))
        >>> score = read_run_score(run)
        >>> score.suite, score.metric, score.value, score.score
        ('dmc', 'final_eval_return', 640.0, 0.64)
    """
    run_dir = Path(run_dir)
    if not (run_dir / _SUMMARY).is_file():
        return None
    method, task, seed = run_identity(run_dir, method_keys, labels)
    summary = json.loads((run_dir / _SUMMARY).read_text())
    suite = _suite_name(task)
    metric, scale = NORMALISED.get(suite, ("final_eval_return", None))
    if metric not in summary:
        raise KeyError(f"{run_dir}/{_SUMMARY} has no {metric!r}; its entries are {sorted(summary)}.")
    value = float(summary[metric])
    return RunScore(
        method=method,
        task=task,
        seed=seed,
        suite=suite,
        metric=metric,
        value=value,
        score=None if scale is None else value / scale,
        frames=int(summary["frames"]),
        path=str(run_dir),
    )


def score_table(scores: list[RunScore]) -> list[TaskScore]:
    """Per task and method: the mean and standard deviation of the run scores across seeds.

    Args:
        scores (list of RunScore): Finished runs.

    Returns:
        One :class:`TaskScore` per ``(task, method)``, sorted by suite, task and method.

    Raises:
        ValueError: two runs of one method, task and seed (the message names both).

    Examples:
        >>> runs = [RunScore("m", "walker_walk", seed, "dmc", "final_eval_return", value, value / 1000, 10, "")
        ...         for seed, value in [(0, 300.0), (1, 500.0)]]
        >>> row = score_table(runs)[0]
        >>> row.seeds, row.mean, row.std, row.score_mean
        ([0, 1], 400.0, 100.0, 0.4)
    """
    groups: dict[tuple[str, str, str], dict[int, RunScore]] = defaultdict(dict)
    for run in scores:
        same = groups[(run.suite, run.task, run.method)].get(run.seed)
        if same is not None:
            raise ValueError(
                f"two runs for method {run.method!r}, task {run.task!r}, seed {run.seed}: {same.path} and "
                f"{run.path}; keep one, or tell them apart with --method-key or --label."
            )
        groups[(run.suite, run.task, run.method)][run.seed] = run
    rows = []
    for (suite, task, method), by_seed in sorted(groups.items()):
        runs = [by_seed[seed] for seed in sorted(by_seed)]
        values = np.array([run.value for run in runs])
        normalised = [run.score for run in runs]
        rows.append(
            TaskScore(
                suite=suite,
                task=task,
                method=method,
                metric=runs[0].metric,
                seeds=sorted(by_seed),
                mean=float(values.mean()),
                std=float(values.std()),
                score_mean=None if None in normalised else float(np.mean(normalised)),
            )
        )
    return rows


def _cell(row: TaskScore) -> str:
    digits = 3 if row.metric.endswith("_rate") else 1
    return f"{row.mean:.{digits}f} ± {row.std:.{digits}f} ({len(row.seeds)})"


def markdown_table(rows: list[TaskScore]) -> str:
    """The score table in markdown: one section per suite, a row per task, a column per method.

    Each cell is ``mean ± std (seeds)`` of the suite's metric.

    Examples:
        >>> row = TaskScore("dmc", "walker_walk", "r2dreamer", "final_eval_return", [0, 1], 400.0, 100.0, 0.4)
        >>> print(markdown_table([row]))
        ### dmc: final_eval_return, mean ± std over seeds (seeds)
        <BLANKLINE>
        | task | r2dreamer |
        | --- | --- |
        | walker_walk | 400.0 ± 100.0 (2) |
        <BLANKLINE>
    """
    lines = []
    for suite in sorted({row.suite for row in rows}):
        in_suite = [row for row in rows if row.suite == suite]
        methods = sorted({row.method for row in in_suite})
        cells = {(row.task, row.method): _cell(row) for row in in_suite}
        metrics = "/".join(sorted({row.metric for row in in_suite}))
        lines += [f"### {suite or 'other'}: {metrics}, mean ± std over seeds (seeds)", ""]
        lines += ["| task | " + " | ".join(methods) + " |", "| --- |" + " --- |" * len(methods)]
        for task in sorted({row.task for row in in_suite}):
            lines.append(f"| {task} | " + " | ".join(cells.get((task, m), "-") for m in methods) + " |")
        lines.append("")
    return "\n".join(lines)


def write_score_table(rows: list[TaskScore], scores: list[RunScore], out: str | Path) -> dict[str, Path]:
    """Write ``scores.md``, ``scores.csv`` (one line per task and method) and ``runs.csv`` (one per run).

    Args:
        rows (list of TaskScore): :func:`score_table`'s output.
        scores (list of RunScore): The runs it was made from.
        out (str or Path): The output directory (created).

    Returns:
        ``{"markdown", "csv", "runs"}``: the paths written.

    Examples:
        >>> import tempfile
        >>> run = RunScore("m", "walker_walk", 0, "dmc", "final_eval_return", 300.0, 0.3, 10, "/runs/a")
        >>> with tempfile.TemporaryDirectory() as out:
        ...     paths = write_score_table(score_table([run]), [run], out)
        ...     print(paths["csv"].read_text().splitlines()[1])
        dmc,walker_walk,m,final_eval_return,1,0,300.0,0.0,0.3
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"markdown": out / "scores.md", "csv": out / "scores.csv", "runs": out / "runs.csv"}
    paths["markdown"].write_text(markdown_table(rows))
    with open(paths["csv"], "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["suite", "task", "method", "metric", "runs", "seeds", "mean", "std", "normalised_mean"])
        for row in rows:
            writer.writerow(
                [
                    row.suite,
                    row.task,
                    row.method,
                    row.metric,
                    len(row.seeds),
                    " ".join(map(str, row.seeds)),
                    row.mean,
                    row.std,
                    "" if row.score_mean is None else row.score_mean,
                ]
            )
    with open(paths["runs"], "w", newline="") as handle:
        fields = list(asdict(scores[0])) if scores else list(RunScore.__dataclass_fields__)
        writer = csv.DictWriter(handle, fieldnames=fields)
        writer.writeheader()
        for run in sorted(scores, key=lambda r: (r.suite, r.task, r.method, r.seed)):
            writer.writerow({k: ("" if v is None else v) for k, v in asdict(run).items()})
    return paths
