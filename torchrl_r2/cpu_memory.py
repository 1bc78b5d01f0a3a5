"""Keep freed CPU memory in the process's heap, so large temporaries stop page-faulting.

Why: glibc's ``malloc`` serves every block above its mmap threshold (at most 32 MiB, usually
far less) with a fresh ``mmap`` and gives it back to the kernel on ``free``. A learner update
allocates and frees the same large activations every step (the encoder's first feature map
at ``tiny``, 16 x 32 frames, is 32 MiB in float32), so every such tensor is touched for the
first time again: one page fault per 4 KiB page, which costs more than the arithmetic. On
the 2-core Xeon of ``benchmarks/RESULTS.md`` an out-of-place multiply of a 32 MiB tensor took
23.7 ms with glibc's defaults and 7.2 ms with freed memory kept; a whole tiny bf16 update
(the cpu_demo's learner) went from 1.12-1.21 s to 0.95-0.96 s of CPU time. The values are
bitwise the same: only where the memory comes from changes.

:func:`retain_freed_memory` sets two glibc options through ``mallopt``: no ``mmap`` for
large blocks (``M_MMAP_MAX = 0``, so they come from the heap and are reused) and no trimming
of the heap's free top (``M_TRIM_THRESHOLD`` at its maximum). The price is that the
process keeps its peak heap: resident memory does not shrink after a peak (about +9% peak
RSS for the tiny update above). It is process-wide and applies to allocations made after
the call; the Trainer calls it when ``train.retain_cpu_memory`` is on (the default).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

__all__ = ["retain_freed_memory"]

# glibc's <malloc.h> option numbers.
_M_TRIM_THRESHOLD = -1
_M_MMAP_MAX = -4
_TRIM_THRESHOLD_MAX = 2**31 - 1

_applied = False


def _glibc() -> ctypes.CDLL | None:
    """The process's glibc, or ``None`` on other C libraries (musl, macOS, Windows)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.gnu_get_libc_version  # only glibc has it (musl does not)
        libc.mallopt
    except (OSError, AttributeError):
        return None
    libc.mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    libc.mallopt.restype = ctypes.c_int
    return libc


def retain_freed_memory() -> bool:
    """Make glibc keep freed blocks for reuse instead of unmapping them (process-wide).

    Call it once, early, in the process that runs the learner. Calling it again does
    nothing. Numerics are unchanged; resident memory stays at its peak.

    Returns:
        ``True`` when the options are set (now or by an earlier call), ``False`` where
        the C library is not glibc (nothing is changed there).

    Examples:
        >>> from torchrl_r2.cpu_memory import retain_freed_memory
        >>> retain_freed_memory() in (True, False)
        True
    """
    global _applied
    if _applied:
        return True
    libc = _glibc()
    if libc is None:
        return False
    # mallopt returns 1 on success, 0 on error.
    if libc.mallopt(_M_MMAP_MAX, 0) != 1 or libc.mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD_MAX) != 1:
        return False
    _applied = True
    return True
