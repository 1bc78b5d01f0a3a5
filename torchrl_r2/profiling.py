"""Named profiler scopes around the phases of a learner update.

``torch.profiler`` shows each scope as a ``record_function`` event named
``r2dreamer::<phase>``; ``benchmarks/bench_update.py --count-ops`` attributes the
kernels of one update to the phases by these names (and by the optimiser's own
``Optimizer.step#...`` scope). Outside a profiler a scope costs about a microsecond,
and under ``torch.compile`` it is traced as a profiler annotation, not a graph break.
"""

from __future__ import annotations

import torch

__all__ = ["SCOPE_PREFIX", "phase_scope"]

#: Prefix of every scope name this package records.
SCOPE_PREFIX = "r2dreamer::"


def phase_scope(phase: str) -> torch.profiler.record_function:
    """A ``record_function`` context named ``r2dreamer::<phase>``.

    Args:
        phase (str): The phase, e.g. ``"imagination"`` or ``"backward"``.

    Examples:
        >>> import torch
        >>> with torch.profiler.profile() as prof:
        ...     with phase_scope("demo"):
        ...         _ = torch.ones(2) + 1
        >>> any(event.name == "r2dreamer::demo" for event in prof.events())
        True
    """
    return torch.profiler.record_function(SCOPE_PREFIX + phase)
