"""Regional compilation: ``torch.compile`` of the per-step cells of the update, not of the whole update.

Why: compiling the whole update (``train.compile="full"``, TorchRL's
``compile_train_step``) unrolls the ``T``-step RSSM loop and the ``H``-step
imagination loop into one graph, which takes minutes to compile on a CPU (about
9 minutes at the "tiny" size). The loops repeat one step, so this module compiles
that step once and the Python loop reuses its graph for every ``t``:

* the RSSM posterior step (:meth:`~torchrl_r2.modules.rssm.R2RSSMRollout.posterior_step`:
  reset mask, block GRU, posterior logits and straight-through sample, forward and
  backward), reused for the ``T`` steps of the training rollout;
* the imagination step (:meth:`~torchrl_r2.objectives.ImaginationActorLoss.imagine_step`:
  the actor's sample and the prior's next state, under ``no_grad``), reused for the
  ``H`` imagined steps;
* each channel RMSNorm of the image encoder (and decoder) with the SiLU after it
  (:meth:`~torchrl_r2.modules.rms_norm.ChannelRMSNorm.compile_step`, forward and
  backward): on the largest maps of the update, eager code makes about ten passes over
  memory where Inductor's fused kernels make two or three.

Everything else stays eager. The step cells take their inputs as separate
one-step tensors of fixed shapes, so with ``dynamic=False`` each compiles once per
batch shape. Compiled cells compute the same maths; Inductor's random numbers
differ from eager ones unless ``torch._inductor.config.fallback_random`` is set (the
posterior's noise is drawn before the loop, in eager, so only the actor's samples
in imagination are affected).

Cost and gain on a 2-core CPU (``benchmarks/RESULTS.md``, issue 15, one thread): the
first update compiles the cells in about 40-50 s cold (seconds with Inductor's on-disk
cache); the update then takes 0.89x the eager time at "tiny" (fp32), 0.73x for the
cpu_demo's learner (bf16, stride-2 encoder) and 0.85x at 12M.
"""
from __future__ import annotations

import importlib
import shutil

import torch
from torch import nn

__all__ = ["COMPILE_MODES", "check_cpu_compiler", "compile_cells", "find_cells", "resolve_compile_mode", "set_cell"]

#: ``train.compile`` values: eager, per-step cells, the whole update.
COMPILE_MODES = ("off", "regional", "full")


def resolve_compile_mode(value, name: str = "compile") -> str:
    """The compile mode of a setting: one of :data:`COMPILE_MODES`; ``True`` is ``"full"``, ``False`` ``"off"``.

    Args:
        value (str or bool): ``"off"``, ``"regional"``, ``"full"`` or a bool (the old setting).
        name (str, optional): The option's name in the error. Defaults to ``"compile"``.

    Returns:
        The mode, a str.

    Examples:
        >>> from torchrl_r2.compile_cells import resolve_compile_mode
        >>> resolve_compile_mode(True), resolve_compile_mode("regional")
        ('full', 'regional')
    """
    if value is True:
        return "full"
    if value is False:
        return "off"
    if isinstance(value, str) and value in COMPILE_MODES:
        return value
    raise ValueError(
        f"{name} must be one of {COMPILE_MODES} (or a bool: True means 'full', False 'off'); got {value!r}."
    )


def set_cell(owner: nn.Module, name: str, function, **options) -> None:
    """Store ``torch.compile(function, **options)`` as ``owner``'s cell ``name``; ``off=True`` drops it.

    The cell lives in ``owner.__dict__``, outside the module's attributes: a function, not a
    submodule or state, so state dicts and ``.to()`` ignore it, and a pickled or deep-copied
    module carries ``None`` in its place (the eager path: compiled code cannot leave its
    process, see :class:`_Cell`). Every
    ``compile_step`` (the posterior step, the imagination step, the fused norms) stores its
    cell this way.

    Args:
        owner (nn.Module): The module whose forward looks the cell up.
        name (str): The key in ``owner.__dict__``.
        function (callable): What to compile.
        **options: ``torch.compile`` keyword arguments, plus ``off`` (bool).

    Examples:
        >>> import torch
        >>> from torchrl_r2.compile_cells import set_cell
        >>> layer = torch.nn.Linear(2, 2)
        >>> set_cell(layer, "_cell", layer.forward, dynamic=False)
        >>> set_cell(layer, "_cell", layer.forward, off=True)
        >>> "_cell" in layer.__dict__
        False
    """
    if options.pop("off", False):
        owner.__dict__.pop(name, None)
        return
    owner.__dict__[name] = _Cell(torch.compile(function, **options))


class _Cell:
    """A compiled cell: called like the function; pickled (a process, ``deepcopy``) as ``None``.

    A compiled function belongs to the process that compiled it and cannot be pickled. A module
    sent to another process (the ``train.collection=async`` collector's policy) therefore arrives
    without its cells and runs the eager path there, which the cells' owners fall back to when
    the cell is ``None``.
    """

    __slots__ = ("function",)

    def __init__(self, function):
        self.function = function

    def __call__(self, *args, **kwargs):
        return self.function(*args, **kwargs)

    def __reduce__(self):
        return (_no_cell, ())


def _no_cell() -> None:
    return None


def check_cpu_compiler(mode: str, device: torch.device | str) -> None:
    """Fail early, with the fix, when Inductor would need a C++ compiler on CPU and there is none.

    TorchInductor builds its CPU kernels with the compiler of ``torch._inductor.config.cpp.cxx``
    (``$CXX`` or ``g++``); without one the first update would fail deep inside ``torch.compile``.

    Args:
        mode (str): A :data:`COMPILE_MODES` value; ``"off"`` needs nothing.
        device (torch.device or str): The learner's device; only CPU is checked.

    Raises:
        RuntimeError: If ``mode`` compiles on CPU and no C++ compiler is on ``PATH``.

    Examples:
        >>> from torchrl_r2.compile_cells import check_cpu_compiler
        >>> check_cpu_compiler("off", "cpu")  # eager: nothing to check
    """
    if mode == "off" or torch.device(device).type != "cpu":
        return
    inductor_config = importlib.import_module("torch._inductor.config")  # loaded lazily by torch
    candidates = inductor_config.cpp.cxx
    candidates = [c for c in (candidates if isinstance(candidates, (list, tuple)) else (candidates,)) if c]
    if not any(shutil.which(c) for c in candidates):
        raise RuntimeError(
            f"train.compile={mode!r} on CPU needs a C++ compiler for TorchInductor (tried "
            f"{', '.join(candidates) or 'none configured'} on PATH; set CXX to choose another). "
            "Install one (Debian/Ubuntu: apt-get install g++) or use train.compile=off."
        )


def find_cells(module: nn.Module) -> list[nn.Module]:
    """The modules under ``module`` that have a compilable per-step cell (``compile_step``).

    Args:
        module (nn.Module): Usually the agent's ``loss_module``.

    Returns:
        The :class:`~torchrl_r2.modules.rssm.R2RSSMRollout` and
        :class:`~torchrl_r2.objectives.ImaginationActorLoss` instances, in module order.

    Examples:
        >>> from torchrl_r2 import R2DreamerConfig, make_agent
        >>> from torchrl_r2.compile_cells import find_cells
        >>> agent = make_agent(R2DreamerConfig(size="tiny"), action_dim=1)
        >>> [type(m).__name__ for m in find_cells(agent.loss_module)]
        ['R2RSSMRollout', 'ImaginationActorLoss']
    """
    from torchrl_r2.modules.rssm import R2RSSMRollout
    from torchrl_r2.objectives.imagination import ImaginationActorLoss

    return [m for m in module.modules() if isinstance(m, (R2RSSMRollout, ImaginationActorLoss))]


def compile_cells(module: nn.Module, **options) -> list[nn.Module]:
    """Compile every per-step cell under ``module`` (regional compilation).

    The cells of :func:`find_cells`, and the norm-activation pairs of the image encoder and
    decoder: each :class:`~torchrl_r2.modules.rms_norm.ChannelRMSNorm` followed by a SiLU is
    fused (:func:`~torchrl_r2.modules.rms_norm.fuse_norm_activations`, same values) and
    compiled as one cell, used when gradients are on (the update; acting stays eager).

    Args:
        module (nn.Module): Usually the agent's ``loss_module``.
        **options: ``torch.compile`` keyword arguments; ``dynamic`` defaults to
            ``False`` (one graph per batch shape, reused for every step). On CUDA,
            ``mode="reduce-overhead"`` captures each cell in a CUDA graph.

    Returns:
        The modules whose cell was compiled: those of :func:`find_cells`, then the fused norms.

    Raises:
        ValueError: If ``module`` has no cell to compile.

    Examples:
        >>> from torchrl_r2 import R2DreamerConfig, make_agent
        >>> from torchrl_r2.compile_cells import compile_cells
        >>> agent = make_agent(R2DreamerConfig(size="tiny"), action_dim=1)
        >>> [type(m).__name__ for m in compile_cells(agent.loss_module)][:3]
        ['R2RSSMRollout', 'ImaginationActorLoss', 'ChannelRMSNorm']
    """
    from torchrl_r2.modules.rms_norm import fuse_norm_activations

    cells = find_cells(module)
    if not cells:
        raise ValueError(
            f"{type(module).__name__} holds no R2RSSMRollout or ImaginationActorLoss; nothing to compile."
        )
    options.setdefault("dynamic", False)
    cells += fuse_norm_activations(module)
    for cell in cells:
        cell.compile_step(**options)
    return cells
