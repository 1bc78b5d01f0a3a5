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
  ``H`` imagined steps of REINFORCE (the pathwise gradient, ``use_reinforce=False``,
  runs the step eagerly, with its graph);
* each channel RMSNorm of the image encoder (and decoder) with the SiLU after it
  (:meth:`~torchrl_r2.modules.rms_norm.ChannelRMSNorm.normalise`, forward and
  backward): on the largest maps of the update, eager code makes about ten passes over
  memory where Inductor's fused kernels make two or three.

This module is the one compile site: the modules expose their step functions and
read the compiled forms through :mod:`torchrl_r2.cells`; only
:func:`torchrl_r2.make_agent` imports this module, which fills those cells in.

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
import os
import shutil

import torch
from torch import nn

from torchrl_r2.cells import set_cell
from torchrl_r2.modules.rms_norm import ChannelRMSNorm, fuse_norm_activations
from torchrl_r2.modules.rssm import R2RSSMRollout
from torchrl_r2.objectives.imagination import ImaginationActorLoss

__all__ = ["check_cpu_compiler", "compile_cell", "compile_cells", "find_cells"]

#: The class of each module with a compilable step -> the step method's name.
STEPS = {R2RSSMRollout: "posterior_step", ImaginationActorLoss: "imagine_step", ChannelRMSNorm: "normalise"}
#: The steps that run without gradients (their compiled form is traced under ``no_grad``).
NO_GRAD_STEPS = ("imagine_step",)


def check_cpu_compiler(mode: str, device: torch.device | str) -> None:
    """Fail early, with the fix, when Inductor would need a C++ compiler on CPU and there is none.

    TorchInductor builds its CPU kernels with the compiler of ``torch._inductor.config.cpp.cxx``
    (``$CXX`` or ``g++``); without one the first update would fail deep inside ``torch.compile``.

    Args:
        mode (str): A :data:`~torchrl_r2.cells.COMPILE_MODES` value; ``"off"`` needs nothing.
        device (torch.device or str): The learner's device; only CPU is checked.

    Raises:
        RuntimeError: If ``mode`` compiles on CPU and no C++ compiler is on ``PATH``.

    Examples:
        >>> check_cpu_compiler("off", "cpu")  # eager: nothing to check
    """
    if mode == "off" or torch.device(device).type != "cpu":
        return
    inductor_config = importlib.import_module("torch._inductor.config")  # loaded lazily by torch
    # TorchInductor's documented default, should the entry be hidden (a patch that deleted it).
    candidates = getattr(inductor_config.cpp, "cxx", (None, os.environ.get("CXX", "g++")))
    candidates = [c for c in (candidates if isinstance(candidates, (list, tuple)) else (candidates,)) if c]
    if not any(shutil.which(c) for c in candidates):
        raise RuntimeError(
            f"train.compile={mode!r} on CPU needs a C++ compiler for TorchInductor (tried "
            f"{', '.join(candidates) or 'none configured'} on PATH; set CXX to choose another). "
            "Install one (Debian/Ubuntu: apt-get install g++) or use train.compile=off."
        )


def find_cells(module: nn.Module) -> list[nn.Module]:
    """The RSSM rollouts and imagination losses under ``module``: the loops whose step is compiled.

    Args:
        module (nn.Module): Usually the agent's ``loss_module``.

    Returns:
        The :class:`~torchrl_r2.modules.rssm.R2RSSMRollout` and
        :class:`~torchrl_r2.objectives.ImaginationActorLoss` instances, in module order.

    Examples:
        >>> from torchrl_r2 import R2DreamerConfig, make_agent
        >>> agent = make_agent(R2DreamerConfig(size="tiny"), action_dim=1)
        >>> [type(m).__name__ for m in find_cells(agent.loss_module)]
        ['R2RSSMRollout', 'ImaginationActorLoss']
    """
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
        >>> agent = make_agent(R2DreamerConfig(size="tiny"), action_dim=1)
        >>> [type(m).__name__ for m in compile_cells(agent.loss_module)][:3]
        ['R2RSSMRollout', 'ImaginationActorLoss', 'ChannelRMSNorm']
    """
    cells = find_cells(module)
    if not cells:
        raise ValueError(f"{type(module).__name__} holds no R2RSSMRollout or ImaginationActorLoss; nothing to compile.")
    options.setdefault("dynamic", False)
    cells += fuse_norm_activations(module)
    for cell in cells:
        compile_cell(cell, **options)
    return cells


def compile_cell(owner: nn.Module, **options) -> None:
    """Store ``torch.compile`` of ``owner``'s step (:data:`STEPS`) as its cell (:func:`torchrl_r2.cells.set_cell`).

    Args:
        owner (nn.Module): An :class:`~torchrl_r2.modules.rssm.R2RSSMRollout`, an
            :class:`~torchrl_r2.objectives.ImaginationActorLoss` or a
            :class:`~torchrl_r2.modules.rms_norm.ChannelRMSNorm`.
        **options: ``torch.compile`` keyword arguments.

    Raises:
        TypeError: ``owner`` has no compilable step.

    Examples:
        >>> import torch
        >>> from torchrl_r2.cells import get_cell
        >>> from torchrl_r2.modules.rms_norm import ChannelRMSNorm
        >>> norm = ChannelRMSNorm(3, activation=torch.nn.SiLU())
        >>> compile_cell(norm, dynamic=False)
        >>> callable(get_cell(norm, "normalise"))
        True
    """
    step = next((name for kind, name in STEPS.items() if isinstance(owner, kind)), None)
    if step is None:
        raise TypeError(f"{type(owner).__name__} has no compilable step; the cells are {[k.__name__ for k in STEPS]}.")
    function = getattr(owner, step)
    if step in NO_GRAD_STEPS:
        function = torch.no_grad()(function)
    set_cell(owner, step, torch.compile(function, **options))
