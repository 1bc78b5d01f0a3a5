"""retain_freed_memory: large blocks come from the reused heap, not from fresh mmaps."""

import subprocess
import sys
import textwrap

import pytest

from torchrl_r2 import cpu_memory

# Runs in a fresh interpreter (the setting is process-wide and cannot be undone): prints how many
# bytes of mmap-ed blocks one 64 MiB tensor added (glibc's mallinfo2().hblkhd), before and after.
_PROBE = textwrap.dedent(
    """
    import ctypes, sys
    import torch
    from torchrl_r2.cpu_memory import retain_freed_memory

    class MallInfo2(ctypes.Structure):
        _fields_ = [(name, ctypes.c_size_t) for name in (
            "arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks",
            "fordblks", "keepcost")]

    libc = ctypes.CDLL("libc.so.6")
    libc.mallinfo2.restype = MallInfo2

    def mmapped_by_one_tensor():
        before = libc.mallinfo2().hblkhd
        tensor = torch.ones(16 * 2**20)  # 64 MiB, above glibc's largest mmap threshold
        added = libc.mallinfo2().hblkhd - before
        del tensor
        return added

    print(mmapped_by_one_tensor())
    print(retain_freed_memory(), retain_freed_memory())
    print(mmapped_by_one_tensor())
    """
)


def _glibc_with_mallinfo2() -> bool:
    libc = cpu_memory._glibc()
    return libc is not None and hasattr(libc, "mallinfo2")


@pytest.mark.skipif(not _glibc_with_mallinfo2(), reason="needs glibc >= 2.33 (mallinfo2)")
def test_large_blocks_stop_being_mmapped():
    output = subprocess.run(
        [sys.executable, "-c", _PROBE], capture_output=True, text=True, check=True, timeout=120
    ).stdout.split("\n")
    before, applied, after = int(output[0]), output[1], int(output[2])
    assert before >= 64 * 2**20  # glibc's default: the tensor is its own mmap
    assert applied == "True True"  # set, and a second call is a no-op that still reports it
    assert after == 0  # now it comes from the heap


def test_other_c_libraries_are_left_alone(monkeypatch):
    monkeypatch.setattr(cpu_memory, "_applied", False)
    monkeypatch.setattr(cpu_memory, "_glibc", lambda: None)
    assert cpu_memory.retain_freed_memory() is False
