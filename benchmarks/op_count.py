"""Kernel count of one learner update: leaf ``aten::`` ops, per phase, from ``torch.profiler``.

Eager GPU updates of this model are launch-bound, so the number of kernels an
update launches is the GPU cost we can measure on a CPU: it does not depend on
the machine or its load. An op counts when it is an ``aten::`` event with no
``aten::`` child (a leaf) and is not a view or metadata op (:data:`NOT_KERNELS`).

Phases, by the innermost scope around the op:

- ``optimizer``: TorchRL/torch's ``Optimizer.step#...`` and ``Optimizer.zero_grad#...``;
- ``backward``: ``r2dreamer::backward`` (:class:`~torchrl_r2.stepper.R2DreamerStepper`);
- ``imagination``: ``r2dreamer::imagination`` (the no-grad rollout of
  :class:`~torchrl_r2.objectives.ImaginationActorLoss`);
- ``world_model``, ``actor``, ``critic``: the forward passes of the loss module's
  ``model_loss``, ``actor_loss`` (less imagination) and ``value_loss``, scoped by
  forward hooks this module adds;
- ``other``: the rest (the loss module's glue, the replay critic, the guard, the
  slow-critic EMA).

Usage (through ``bench_update.py``):
    python benchmarks/bench_update.py --count-ops --methods r2dreamer --size tiny \
        --batch 16 --length 32 --horizon 15
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import torch
from torch import nn

from torchrl_r2.profiling import SCOPE_PREFIX, phase_scope

__all__ = ["NOT_KERNELS", "PHASES", "count_update_ops", "leaf_kernels"]

#: ``aten::`` ops left out of the count: views, allocation and metadata, no kernel of their own.
NOT_KERNELS = frozenset(
    "aten::" + name
    for name in (
        "as_strided view reshape _reshape_alias empty empty_strided empty_like resolve_conj resolve_neg "
        "t transpose expand unsqueeze squeeze select slice permute detach alias unbind split "
        "split_with_sizes chunk narrow lift_fresh _unsafe_view unfold view_as expand_as diagonal movedim "
        "numpy_T contiguous to _to_copy_noop result_type is_nonzero item _local_scalar_dense size stride dim"
    ).split()
)

#: The phases of :func:`count_update_ops`, in update order.
PHASES = ("world_model", "imagination", "actor", "critic", "backward", "optimizer", "other")

# Scope name -> phase; the optimiser's scopes are matched by prefix.
_SCOPES = {
    SCOPE_PREFIX + "world_model": "world_model",
    SCOPE_PREFIX + "imagination": "imagination",
    SCOPE_PREFIX + "actor": "actor",
    SCOPE_PREFIX + "critic": "critic",
    SCOPE_PREFIX + "backward": "backward",
}
_OPTIMIZER_SCOPES = ("Optimizer.step#", "Optimizer.zero_grad#")


def _phase_of(event) -> str:
    """The phase of the innermost known scope above ``event``."""
    parent = event.cpu_parent
    while parent is not None:
        if parent.name in _SCOPES:
            return _SCOPES[parent.name]
        if parent.name.startswith(_OPTIMIZER_SCOPES):
            return "optimizer"
        parent = parent.cpu_parent
    return "other"


def leaf_kernels(events) -> Iterator:
    """The events of a profile that count as kernels (leaf ``aten::`` ops, no views).

    Args:
        events: ``prof.events()`` of a ``torch.profiler.profile``.

    Examples:
        >>> with torch.profiler.profile() as prof:
        ...     x = torch.ones(3).view(1, 3)  # ones -> empty (not counted) and fill_; the view does not count
        ...     y = torch.exp(x * x)          # a mul and an exp
        >>> sorted(event.name for event in leaf_kernels(prof.events()))
        ['aten::exp', 'aten::fill_', 'aten::mul']
    """
    for event in events:
        if not event.name.startswith("aten::") or event.name in NOT_KERNELS:
            continue
        if any(child.name.startswith("aten::") for child in event.cpu_children):
            continue
        yield event


@contextmanager
def _forward_scopes(modules: dict[str, nn.Module]) -> Iterator[None]:
    """Open ``r2dreamer::<phase>`` around each module's forward (public forward hooks)."""
    handles, open_scopes = [], {}
    for phase, module in modules.items():

        def enter(module, args, phase=phase):
            open_scopes[phase] = scope = phase_scope(phase)
            scope.__enter__()

        def leave(module, args, output, phase=phase):
            open_scopes.pop(phase).__exit__(None, None, None)

        handles.append(module.register_forward_pre_hook(enter))
        handles.append(module.register_forward_hook(leave))
    try:
        yield
    finally:
        for handle in handles:
            handle.remove()


def count_update_ops(update: Callable[[], object], loss_module: nn.Module, *, top: int = 12) -> dict:
    """Profile one call of ``update`` and count its kernels, in total and per phase.

    Args:
        update (callable): One learner update (``lambda: agent.update(batch)``); run
            it once unprofiled first so one-time work (lazy init) is not counted.
        loss_module (nn.Module): The agent's ``DreamerV3Loss`` (its ``model_loss``,
            ``actor_loss`` and ``value_loss`` forward passes are scoped).
        top (int, optional): How many of the most frequent ops to list. Defaults to 12.

    Returns:
        dict: ``total`` (int), ``phases`` ({phase: int} over :data:`PHASES`) and
        ``top_ops`` ({op: count}, the ``top`` most frequent).
    """
    modules = {
        "world_model": loss_module.model_loss,
        "actor": loss_module.actor_loss,
        "critic": loss_module.value_loss,
    }
    with _forward_scopes(modules), torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as prof:
        update()
    phases = Counter({phase: 0 for phase in PHASES})
    ops = Counter()
    for event in leaf_kernels(prof.events()):
        phases[_phase_of(event)] += 1
        ops[event.name] += 1
    return {
        "total": sum(phases.values()),
        "phases": {phase: phases[phase] for phase in PHASES},
        "top_ops": dict(ops.most_common(top)),
    }
