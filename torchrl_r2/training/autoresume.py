"""``resume="auto"``: a run continues where its own directory left off (what a rerun sweep needs).

A sweep gives each of its runs a fixed directory (the recipe's ``hydra.sweep.subdir``:
``<task>/<method>/seed<seed>`` under ``hydra.sweep.dir``, no timestamp), so running the
same multirun command again finds every run where it stopped. With
``RunConfig.resume="auto"`` (``resume=auto`` in the recipe; the sweep presets set it)
:func:`~torchrl_r2.training.recipe.train_or_resume` reads the run directory and picks one of three:

* **finished**: ``summary.json`` is there and counts at least ``train.steps``
  frames. The run is skipped: its summary is returned, no env and no network is
  built, nothing in the directory changes.
* **unfinished**: a complete checkpoint is there (``checkpoints/latest``, see
  :func:`~torchrl_r2.training.checkpoint.resolve_checkpoint`). The run resumes from
  the newest one, as ``resume=<run dir>`` would. A finished run asked for more frames
  (a larger ``train.steps``) is unfinished too, and trains on.
* **new**: neither. The run starts from scratch.

A :class:`~torchrl_r2.training.Trainer` built with ``resume="auto"`` applies the same
rule through :func:`resolve_auto_resume`, minus the skip: it resumes or starts fresh.
Two processes must not run in one directory at once: rerun a sweep after its jobs have
stopped (or been preempted), not while they still run.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

from torchrl_r2.training.checkpoint import resolve_checkpoint
from torchrl_r2.training.run_config import RunConfig

__all__ = ["AUTO", "RUN_STATES", "finished_summary", "resolve_auto_resume", "run_state"]

#: The value of ``RunConfig.resume`` that picks the run directory's own state.
AUTO = "auto"
#: What :func:`run_state` can answer.
RUN_STATES = ("finished", "unfinished", "new")
_SUMMARY = "summary.json"

log = logging.getLogger(__name__)


def finished_summary(run_dir: Path, frames: int) -> dict | None:
    """The run's ``summary.json`` when it counts at least ``frames`` frames, else ``None``.

    Examples:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as run:
        ...     finished_summary(Path(run), 1000) is None
        True
    """
    path = run_dir / _SUMMARY
    if not path.is_file():
        return None
    summary = json.loads(path.read_text())
    return summary if int(summary.get("frames", -1)) >= frames else None


def _has_checkpoint(run_dir: Path) -> bool:
    try:
        resolve_checkpoint(run_dir)
    except FileNotFoundError:
        return False
    return True


def run_state(run_dir: str | Path, frames: int) -> str:
    """Where the run in ``run_dir`` stands for a budget of ``frames`` env frames: one of :data:`RUN_STATES`.

    Args:
        run_dir (str or Path): The run directory (need not exist).
        frames (int): The frames the run is to reach (``train.steps``).

    Returns:
        ``"finished"`` (a ``summary.json`` of at least ``frames`` frames), ``"unfinished"``
        (a complete checkpoint, no such summary) or ``"new"``.

    Examples:
        >>> import json, tempfile
        >>> from pathlib import Path
        >>> with tempfile.TemporaryDirectory() as run:
        ...     before = run_state(run, 1000)
        ...     _ = (Path(run) / "summary.json").write_text(json.dumps({"frames": 1000}))
        ...     before, run_state(run, 1000), run_state(run, 2000)
        ('new', 'finished', 'new')
    """
    run_dir = Path(run_dir)
    if finished_summary(run_dir, frames) is not None:
        return "finished"
    return "unfinished" if _has_checkpoint(run_dir) else "new"


def resolve_auto_resume(train: RunConfig) -> RunConfig:
    """``train`` with ``resume="auto"`` replaced by what its run directory holds (other values unchanged).

    Args:
        train (RunConfig): A run's settings.

    Returns:
        A copy with ``resume=train.run_dir`` when the run directory holds a complete
        checkpoint, ``resume=""`` (a fresh start) when it does not; ``train`` itself
        when ``resume`` is not ``"auto"``.

    Examples:
        >>> import tempfile
        >>> from torchrl_r2.training import RunEnvSettings
        >>> with tempfile.TemporaryDirectory() as run:
        ...     config = RunConfig(env=RunEnvSettings(task="cartpole_balance"), run_dir=run, resume="auto")
        ...     resolve_auto_resume(config).resume
        ''
    """
    if train.resume != AUTO:
        return train
    resume = train.run_dir if _has_checkpoint(Path(train.run_dir)) else ""
    return dataclasses.replace(train, resume=resume)
