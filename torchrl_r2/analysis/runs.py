"""Read what a :class:`~torchrl_r2.training.Trainer` run directory holds.

A run directory has ``config.json`` (the recipe's tree: ``"model"``, the
``R2DreamerConfig``, then ``RunConfig``'s groups ``"env"``, ``"train"``, ``"eval"``,
``"logger"``, ``"checkpoint"`` and its top-level settings; runs written before the grouped
layout hold a flat ``"train"`` and are read as if grouped, see
:func:`~torchrl_r2.training.saved_configs.upgrade_saved`), ``eval.jsonl`` (one ``{"frames", "returns",
"return_mean"}`` line per evaluation) and ``checkpoints/`` (see
:mod:`torchrl_r2.training.checkpoint`). :func:`load_agent` rebuilds the learner
from a checkpoint, :func:`read_eval_history` parses the evaluations and
:func:`find_run_dirs` collects run directories below some roots and
:func:`read_run_curve` turns one into a labelled :class:`RunCurve`.
"""

from __future__ import annotations

import contextlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from torchrl_r2.agent import R2DreamerAgent, make_agent
from torchrl_r2.config import R2DreamerConfig
from torchrl_r2.training.checkpoint import load_checkpoint_state, resolve_checkpoint
from torchrl_r2.training.run_config import RunConfig
from torchrl_r2.training.run_env import agent_shapes, make_run_env
from torchrl_r2.training.safe_load import check_tensors
from torchrl_r2.training.saved_configs import upgrade_saved

__all__ = [
    "RunCurve",
    "configs_from_saved",
    "find_run_dirs",
    "load_agent",
    "read_config",
    "read_eval_history",
    "read_run_curve",
    "run_identity",
]

_CONFIG = "config.json"
_EVAL = "eval.jsonl"


def configs_from_saved(saved: dict) -> tuple[R2DreamerConfig, RunConfig]:
    """Rebuild ``(R2DreamerConfig, RunConfig)`` from a saved config (``config.json``, a checkpoint's).

    Every layout an earlier version wrote loads
    (:func:`~torchrl_r2.training.saved_configs.upgrade_saved`): the flat run settings
    of the first runs, a model config saved before the training-maths options (it gets
    the values that run trained with, TorchRL's: ``"probs"``, ``0.01``, ``False``,
    ``"torchrl"``, so its checkpoint loads and behaves as it did), the methods' flat
    settings, and ``rep_loss`` with every method's nested settings.

    Examples:
        >>> model, _ = configs_from_saved({"model": {"size": "tiny"}, "train": {}})
        >>> model.optimizer, model.straight_through, model.method.name
        ('torchrl', 'probs', 'r2dreamer')
        >>> flat = {"model": {"size": "tiny", "rep_loss": "dreamerpro", "num_prototypes": 64}, "train": {}}
        >>> configs_from_saved(flat)[0].method.num_prototypes
        64
    """
    tree = upgrade_saved(saved)
    run = {key: value for key, value in tree.items() if key not in ("model", "resolved")}
    return R2DreamerConfig(**tree["model"]), RunConfig.from_tree(run)


def read_config(run_dir: str | Path) -> dict:
    """Return the dict of a run's ``config.json``, in the grouped layout (``config["env"]["task"]``).

    A run written before the grouped layout (a flat ``"train"``) comes back grouped
    (:func:`~torchrl_r2.training.saved_configs.upgrade_saved`).

    Args:
        run_dir (str or Path): A run directory written by the Trainer.

    Raises:
        FileNotFoundError: naming the run directory when ``config.json`` is missing.

    Examples:
        >>> import json, tempfile
        >>> from pathlib import Path
        >>> with tempfile.TemporaryDirectory() as run:
        ...     old = {"model": {}, "train": {"task": "reacher_easy", "frames": 1000}}
        ...     _ = (Path(run) / "config.json").write_text(json.dumps(old))
        ...     read_config(run)["env"]["task"], read_config(run)["train"]["steps"]
        ('reacher_easy', 1000)
    """
    path = Path(run_dir) / _CONFIG
    if not path.is_file():
        raise FileNotFoundError(f"{str(run_dir)!r} is not a run directory: it has no {_CONFIG}.")
    return upgrade_saved(json.loads(path.read_text()))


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

    Examples:
        >>> import tempfile
        >>> from pathlib import Path
        >>> with tempfile.TemporaryDirectory() as root:
        ...     for name in ("walker_walk/seed0", "walker_walk/seed1", "notes"):
        ...         (Path(root) / name).mkdir(parents=True)
        ...     for name in ("walker_walk/seed0", "walker_walk/seed1"):
        ...         for file in ("config.json", "eval.jsonl"):
        ...             _ = (Path(root) / name / file).write_text("{}")
        ...     [run.name for run in find_run_dirs([root])]
        ['seed0', 'seed1']
    """
    found = set()
    for path in map(Path, paths):
        candidates = [path] if (path / _EVAL).is_file() else [p.parent for p in path.rglob(_EVAL)]
        found.update(run.resolve() for run in candidates if (run / _CONFIG).is_file())
    if not found:
        raise FileNotFoundError(f"no run directory (with {_CONFIG} and {_EVAL}) at or below {[str(p) for p in paths]}.")
    return sorted(found)


def load_agent(
    path: str | Path, *, device: torch.device | str = "cpu"
) -> tuple[R2DreamerAgent, R2DreamerConfig, RunConfig]:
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
        ArtefactError: its ``state.pt`` is refused (it would run code: files are read with
            ``torch.load(weights_only=True)``), damaged, of a newer format, or holds a tensor
            that does not fit the rebuilt model (the message names the entry).
    """
    directory = resolve_checkpoint(path)
    state = load_checkpoint_state(directory, map_location=device)
    model, train = configs_from_saved(state["config"])
    # The shapes come from the run's own task, as in the Trainer.
    with contextlib.closing(make_run_env(model, train, seed=train.seed)) as probe:
        action_spec, observation_shape = agent_shapes(probe, train.env.from_pixels)
    agent = make_agent(model, observation_shape=observation_shape, action_spec=action_spec, device=device)
    check_tensors(state["agent"], agent.state_dict(), directory / "state.pt")
    agent.load_state_dict(state["agent"])
    return agent, model, train


@dataclass
class RunCurve:
    """One run's evaluation curve.

    Attributes:
        method (str): Label of the method (from the run's config).
        task (str): ``env.task``.
        seed (int): ``seed``.
        frames (ndarray): ``(evaluations,)`` increasing env frames of the evaluations.
        values (ndarray): ``(evaluations,)`` the metric at those frames.
        path (str): The run directory.
    """

    method: str
    task: str
    seed: int
    frames: np.ndarray
    values: np.ndarray
    path: str = ""


def _lookup(config: dict, dotted: str, run_dir: Path):
    value = config
    for part in dotted.split("."):
        if not isinstance(value, dict) or part not in value:
            raise KeyError(f"{run_dir}/config.json has no {dotted!r} (missing {part!r}).")
        value = value[part]
    return value


def run_identity(
    run_dir: str | Path,
    method_keys: tuple[str, ...] = ("model.method.name",),
    labels: dict[str, str] | None = None,
) -> tuple[str, str, int]:
    """``(method, task, seed)`` of a run directory, from its ``config.json``.

    Old runs answer today's names (:func:`read_config` upgrades them). The method is the
    values of ``method_keys`` joined by ``"/"``, renamed by ``labels``.

    Raises:
        KeyError: ``config.json`` lacks one of the entries (the message names it).

    Examples:
        >>> import json, tempfile
        >>> from pathlib import Path
        >>> run = Path(tempfile.mkdtemp())
        >>> config = {"model": {"method": {"name": "r2dreamer"}}, "env": {"task": "hopper"}, "seed": 3}
        >>> _ = (run / "config.json").write_text(json.dumps(config))
        >>> run_identity(run, labels={"r2dreamer": "R2-Dreamer"})
        ('R2-Dreamer', 'hopper', 3)
    """
    run_dir = Path(run_dir)
    config = read_config(run_dir)
    method = "/".join(str(_lookup(config, key, run_dir)) for key in method_keys)
    task = str(_lookup(config, "env.task", run_dir))
    return (labels or {}).get(method, method), task, int(_lookup(config, "seed", run_dir))


def read_run_curve(
    run_dir: str | Path,
    *,
    metric: str = "return_mean",
    method_keys: tuple[str, ...] = ("model.method.name",),
    labels: dict[str, str] | None = None,
) -> RunCurve:
    """Read one run directory into a :class:`RunCurve`.

    Args:
        run_dir (str or Path): With ``config.json`` and ``eval.jsonl``.
        metric (str, optional): Entry of each eval line. Defaults to ``"return_mean"``.
        method_keys (tuple of str, optional): Dotted ``config.json`` entries whose
            values, joined by ``"/"``, name the method (today's names, e.g.
            ``"model.method.lambda_barlow"``, for old runs too). Defaults to
            ``("model.method.name",)``.
        labels (dict, optional): Renames methods (``{"r2dreamer": "R2-Dreamer"}``).

    Returns:
        The run's curve.

    Examples:
        >>> import tempfile
        >>> from pathlib import Path
        >>> run = Path(tempfile.mkdtemp())
        >>> _ = (run / "config.json").write_text('{"model": {"method": {"name": "r2dreamer"}}, '
        ...                                      '"env": {"task": "hopper"}, "seed": 3}')
        >>> _ = (run / "eval.jsonl").write_text('{"frames": 0, "return_mean": 1.5}\\n')
        >>> curve = read_run_curve(run, labels={"r2dreamer": "R2-Dreamer"})
        >>> curve.method, curve.task, curve.seed, curve.values.tolist()
        ('R2-Dreamer', 'hopper', 3, [1.5])
    """
    run_dir = Path(run_dir)
    method, task, seed = run_identity(run_dir, method_keys, labels)
    history = read_eval_history(run_dir)
    missing = [entry["frames"] for entry in history if metric not in entry]
    if missing:
        raise KeyError(
            f"{run_dir}/eval.jsonl has no {metric!r} at frames {missing[:5]}; its entries have {sorted(history[0])}."
        )
    return RunCurve(
        method=method,
        task=task,
        seed=seed,
        frames=np.array([entry["frames"] for entry in history], dtype=np.float64),
        values=np.array([entry[metric] for entry in history], dtype=np.float64),
        path=str(run_dir),
    )
