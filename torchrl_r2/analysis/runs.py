"""Read what a :class:`~torchrl_r2.training.Trainer` run directory holds.

A run directory has ``config.json`` (``{"model": ..., "train": ...}``, the two
dataclasses as dicts), ``eval.jsonl`` (one ``{"frames", "returns",
"return_mean"}`` line per evaluation) and ``checkpoints/`` (see
:mod:`torchrl_r2.training.checkpoint`). :func:`load_agent` rebuilds the learner
from a checkpoint, :func:`read_eval_history` parses the evaluations and
:func:`find_run_dirs` collects run directories below some roots.
"""
from __future__ import annotations

import json
from pathlib import Path

import torch

from torchrl_r2.agent import R2DreamerAgent, make_agent
from torchrl_r2.config import R2DreamerConfig
from torchrl_r2.envs import make_dmc_env
from torchrl_r2.training.checkpoint import resolve_checkpoint
from torchrl_r2.training.config import TrainConfig

__all__ = ["configs_from_saved", "find_run_dirs", "load_agent", "read_config", "read_eval_history"]

_CONFIG = "config.json"
_EVAL = "eval.jsonl"


def configs_from_saved(saved: dict) -> tuple[R2DreamerConfig, TrainConfig]:
    """Rebuild ``(R2DreamerConfig, TrainConfig)`` from a saved ``{"model", "train"}`` dict."""
    return R2DreamerConfig(**saved["model"]), TrainConfig(**saved["train"])


def read_config(run_dir: str | Path) -> dict:
    """Return the ``{"model": {...}, "train": {...}}`` dict of a run's ``config.json``.

    Raises:
        FileNotFoundError: naming the run directory when ``config.json`` is missing.
    """
    path = Path(run_dir) / _CONFIG
    if not path.is_file():
        raise FileNotFoundError(f"{str(run_dir)!r} is not a run directory: it has no {_CONFIG}.")
    return json.loads(path.read_text())


def read_eval_history(run_dir: str | Path) -> list[dict]:
    """Return a run's evaluations, sorted by frames, one entry per frame count.

    A resumed run appends to ``eval.jsonl``, so a frame count evaluated before a
    kill and again after the resume appears twice; the later line wins.

    Args:
        run_dir (str or Path): A run directory with ``eval.jsonl``.

    Returns:
        ``[{"frames": int, "returns": list[float], "return_mean": float, ...}]``,
        frames increasing.

    Raises:
        FileNotFoundError: no ``eval.jsonl``. ValueError: an empty file or a line
        without ``frames`` (the message names the file and line).

    Examples:
        >>> import json, tempfile
        >>> from pathlib import Path
        >>> run = Path(tempfile.mkdtemp())
        >>> lines = [{"frames": 0, "return_mean": 1.0}, {"frames": 500, "return_mean": 2.0},
        ...          {"frames": 500, "return_mean": 3.0}]
        >>> _ = (run / "eval.jsonl").write_text("".join(json.dumps(x) + "\\n" for x in lines))
        >>> [(e["frames"], e["return_mean"]) for e in read_eval_history(run)]
        [(0, 1.0), (500, 3.0)]
    """
    path = Path(run_dir) / _EVAL
    if not path.is_file():
        raise FileNotFoundError(f"{str(run_dir)!r} has no {_EVAL} (no evaluation was written yet).")
    by_frames: dict[int, dict] = {}
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        entry = json.loads(line)
        if "frames" not in entry:
            raise ValueError(f"{path}:{number} has no 'frames' entry; got keys {sorted(entry)}.")
        by_frames[int(entry["frames"])] = entry
    if not by_frames:
        raise ValueError(f"{path} holds no evaluation.")
    return [by_frames[frames] for frames in sorted(by_frames)]


def find_run_dirs(paths: list[str | Path]) -> list[Path]:
    """Return the run directories (with ``config.json`` and ``eval.jsonl``) at or below ``paths``.

    Args:
        paths (list of str or Path): Run directories or folders holding them at
            any depth.

    Returns:
        Sorted, without duplicates.

    Raises:
        FileNotFoundError: naming the paths when none of them holds a run.
    """
    found = set()
    for path in map(Path, paths):
        candidates = [path] if (path / _EVAL).is_file() else [p.parent for p in path.rglob(_EVAL)]
        found.update(run.resolve() for run in candidates if (run / _CONFIG).is_file())
    if not found:
        raise FileNotFoundError(
            f"no run directory (with {_CONFIG} and {_EVAL}) at or below {[str(p) for p in paths]}."
        )
    return sorted(found)


def load_agent(
    path: str | Path, *, device: torch.device | str = "cpu"
) -> tuple[R2DreamerAgent, R2DreamerConfig, TrainConfig]:
    """Rebuild the learner a run saved and load its newest (or the named) checkpoint.

    The configuration comes from the checkpoint itself, so a checkpoint directory
    copied out of its run works too. The action and observation shapes come from
    a probe of the run's task (as in the Trainer), so dm_control is needed.

    Args:
        path (str or Path): A run directory (its ``checkpoints/latest``) or a
            checkpoint directory (``.../checkpoints/step_<frames>``).
        device (torch.device or str, optional): Where the networks go. Defaults
            to ``"cpu"``.

    Returns:
        ``(agent, model_config, train_config)``.

    Raises:
        FileNotFoundError: no complete checkpoint at ``path``.
    """
    directory = resolve_checkpoint(path)
    state = torch.load(directory / "state.pt", weights_only=False, map_location=device)
    model, train = configs_from_saved(state["config"])
    # The shapes come from the run's own task, as in the Trainer.
    probe = make_dmc_env(
        train.task,
        from_pixels=train.from_pixels,
        image_size=train.image_size,
        action_repeat=train.action_repeat,
        time_limit=train.time_limit,
    )
    observation_key = "pixels" if train.from_pixels else "observation"
    action_dim = probe.action_spec.shape[-1]
    observation_shape = tuple(probe.observation_spec[observation_key].shape)
    probe.close()
    agent = make_agent(model, action_dim, observation_shape, device=device)
    agent.load_state_dict(state["agent"])
    return agent, model, train
