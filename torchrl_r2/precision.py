"""Which precision the learner runs in: bf16 autocast only where the device computes bf16 natively.

Why: a bfloat16 autocast of the forward pass (:class:`~torchrl_r2.stepper.R2DreamerStepper`)
is a large speed-up where the hardware has bf16 arithmetic (CUDA from compute
capability 8.0; CPUs with AVX512-BF16 or AMX tiles) and a large slow-down where it
has not: there oneDNN and ATen emulate it, and a matmul or convolution runs
24-35x slower than in float32 (a 2-core AMD EPYC with AVX2 only, one thread:
a [1024, 512] x [512, 512] matmul 12.4 against 435 ms, the encoder's first
convolution 0.78 against 18.5 ms). ``train.mixed_precision="auto"`` (the default
of every run config) therefore asks the device; ``True`` and ``False`` force it.

The rule is :func:`resolve_mixed_precision`; :func:`native_bf16` is the probe, which
tests replace to check both answers.
"""

from __future__ import annotations

import platform
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass

import torch

__all__ = ["MIXED_PRECISION_SETTINGS", "PrecisionChoice", "native_bf16", "resolve_mixed_precision"]

#: ``train.mixed_precision`` values: ask the device, force bf16 autocast, force float32.
MIXED_PRECISION_SETTINGS = ("auto", True, False)

#: Devices already warned about a forced bf16 without native support (one warning per process and device).
_WARNED: set[str] = set()


@dataclass(frozen=True)
class PrecisionChoice:
    """The precision a run uses, and why (what ``config.json`` and ``summary.json`` record).

    Attributes:
        setting (str): The setting as given: ``"auto"``, ``"true"`` or ``"false"``.
        mixed_precision (bool): Whether the learner's forward pass runs under bf16 autocast.
        native_bf16 (bool): The probe's answer for the device.
        reason (str): One sentence: the device, what the probe found, and the consequence.
    """

    setting: str
    mixed_precision: bool
    native_bf16: bool
    reason: str

    @property
    def dtype(self) -> str:
        """``"bfloat16"`` or ``"float32"``: the compute dtype of the learner's matrix products."""
        return "bfloat16" if self.mixed_precision else "float32"

    def as_dict(self) -> dict:
        """The fields and ``dtype``, JSON-ready."""
        return {**asdict(self), "dtype": self.dtype}


def native_bf16(device: torch.device | str) -> tuple[bool, str]:
    """Whether ``device`` computes bfloat16 natively, and what was found.

    CUDA: compute capability 8.0 or newer (Ampere on). CPU on x86-64: oneDNN's bf16
    path (``torch.ops.mkldnn._is_mkldnn_bf16_supported``) together with AVX512-BF16
    instructions or AMX tiles; oneDNN also reports bf16 on plain AVX-512, where it
    emulates it. Other CPUs (ARM): oneDNN's own answer, which there means the bf16
    extension. Any other device: no.

    Args:
        device (torch.device or str): The learner's device.

    Returns:
        ``(native, found)``: a bool and a short description of the hardware.

    Examples:
        >>> native, found = native_bf16("cpu")
        >>> isinstance(native, bool) and found.startswith("CPU")
        True
    """
    device = torch.device(device)
    if device.type == "cuda":
        major, minor = torch.cuda.get_device_capability(device)
        name = torch.cuda.get_device_name(device)
        return (major, minor) >= (8, 0), f"CUDA {name}, compute capability {major}.{minor}"
    if device.type != "cpu":
        return False, f"device type {device.type!r}"
    capability = torch.backends.cpu.get_cpu_capability()
    onednn = bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    if platform.machine().lower() in ("x86_64", "amd64", "i386", "i686"):
        avx512_bf16, amx = torch.cpu._is_avx512_bf16_supported(), torch.cpu._is_amx_tile_supported()
        found = f"CPU {capability}, AVX512-BF16 {'yes' if avx512_bf16 else 'no'}, AMX {'yes' if amx else 'no'}"
        return onednn and (avx512_bf16 or amx), found
    return onednn, f"CPU {capability} ({platform.machine()}), oneDNN bf16 {'yes' if onednn else 'no'}"


def _setting_text(setting: object) -> str:
    if setting is True or setting is False:
        return str(setting).lower()
    if setting == "auto":
        return "auto"
    raise ValueError(
        f"train.mixed_precision={setting!r} is unknown; choose 'auto' (bf16 where the device computes it "
        "natively), true or false."
    )


def resolve_mixed_precision(
    setting: str | bool,
    device: torch.device | str,
    *,
    probe: Callable[[torch.device | str], tuple[bool, str]] | None = None,
) -> PrecisionChoice:
    """The precision for ``setting`` on ``device``: ``"auto"`` asks the device, a bool forces it.

    ``"auto"``: bf16 autocast where ``probe`` finds native bf16, float32 everywhere else.
    ``True`` where the device has no native bf16 runs bf16 as asked and warns once per
    process (``RuntimeWarning``) with the slowdown to expect.

    Args:
        setting (str or bool): ``"auto"``, ``True`` or ``False`` (:data:`MIXED_PRECISION_SETTINGS`).
        device (torch.device or str): The learner's device.

    Keyword Args:
        probe (callable, optional): ``device -> (native, found)``. Defaults to this module's
            :func:`native_bf16`, looked up at each call.

    Returns:
        A :class:`PrecisionChoice`.

    Raises:
        ValueError: ``setting`` is none of the three.

    Examples:
        >>> choice = resolve_mixed_precision("auto", "cpu", probe=lambda d: (False, "CPU AVX2"))
        >>> choice.mixed_precision, choice.dtype
        (False, 'float32')
        >>> resolve_mixed_precision("auto", "cpu", probe=lambda d: (True, "CPU AVX512")).dtype
        'bfloat16'
        >>> resolve_mixed_precision(False, "cpu", probe=lambda d: (True, "CPU AVX512")).reason
        'train.mixed_precision=false: float32 (CPU AVX512)'
    """
    text = _setting_text(setting)
    native, found = (probe or native_bf16)(device)
    if setting is False:
        return PrecisionChoice(text, False, native, f"train.mixed_precision=false: float32 ({found})")
    if setting == "auto":
        consequence = "bf16 autocast" if native else "float32"
        verdict = "native bf16" if native else "no native bf16"
        return PrecisionChoice(text, native, native, f"auto: {verdict} ({found}), so {consequence}")
    if not native:
        key = str(torch.device(device))
        if key not in _WARNED:
            _WARNED.add(key)
            warnings.warn(
                f"train.mixed_precision=true on a device without native bf16 ({found}): bf16 is emulated "
                "there, and each matmul or convolution of the learner runs about 24-35x slower than in "
                "float32 (measured on an AVX2-only AMD EPYC). Use train.mixed_precision=auto or false.",
                RuntimeWarning,
                stacklevel=2,
            )
    return PrecisionChoice(text, True, native, f"train.mixed_precision=true: bf16 autocast ({found})")
