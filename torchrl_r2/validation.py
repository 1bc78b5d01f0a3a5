"""Input checks that turn a wrong key, shape, dtype or setting into one clear error.

Every message names the entry (or option), what was expected and what came.
The checks read metadata only (keys, shapes, dtypes, devices), so they cost
microseconds and no host sync. The public losses and :meth:`R2DreamerAgent.update`
run them on every call, before any network runs.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

__all__ = [
    "check_conv_args",
    "check_entries",
    "check_env_settings",
    "check_fields",
    "check_image_size",
    "check_number",
    "check_positive_int",
    "check_registration",
    "entry_name",
]


def entry_name(key: NestedKey) -> str:
    """``"state"`` or ``"('next', 'reward')"``, as keys are written in messages."""
    return repr(key) if isinstance(key, str) else repr(tuple(key))


def _dtype_text(dtype) -> str:
    return "a floating-point dtype" if dtype == "float" else f"dtype {dtype}"


def _dtype_ok(actual: torch.dtype, expected) -> bool:
    return actual.is_floating_point if expected == "float" else actual == expected


def _shape_text(batch: tuple[int, ...], trailing: tuple[int, ...]) -> str:
    return "[" + ", ".join(map(str, (*batch, *trailing))) + "]"


def check_entries(
    tensordict: TensorDictBase,
    expected: Mapping[NestedKey, tuple[Sequence[tuple[int, ...]], object]],
    *,
    owner: str,
    device: torch.device | None = None,
) -> None:
    """Check that each entry exists with an allowed trailing shape and dtype.

    Args:
        tensordict (TensorDictBase): The input; shapes are checked after its batch dims.
        expected (mapping): ``key -> (shapes, dtype)``: the trailing shapes allowed
            (e.g. ``[(1,), ()]``; ``None``: any) and a ``torch.dtype``, ``"float"``
            or ``None`` (any).
        owner (str): Who checks (starts each message).
        device (torch.device, optional): Where every entry must live.

    Raises:
        KeyError: an entry is missing (the message lists the present keys).
        TypeError: an entry is not a tensor or has the wrong dtype.
        ValueError: an entry has the wrong shape or device.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"reward": torch.zeros(2, 3, 1, dtype=torch.int64)}, [2, 3])
        >>> check_entries(td, {"reward": ([(1,)], "float")}, owner="MyLoss")
        Traceback (most recent call last):
        ...
        TypeError: MyLoss: entry 'reward' must have a floating-point dtype; got torch.int64.
    """
    batch = tuple(tensordict.batch_size)
    for key, (shapes, dtype) in expected.items():
        value = tensordict.get(key, None)
        name = entry_name(key)
        if value is None:
            present = ", ".join(sorted(map(entry_name, tensordict.keys(True, True))))
            raise KeyError(f"{owner}: entry {name} is missing; the input has {present}.")
        if not isinstance(value, torch.Tensor):
            raise TypeError(f"{owner}: entry {name} must be a tensor; got {type(value).__name__}.")
        trailing = tuple(value.shape[len(batch) :])
        if shapes is not None and trailing not in [tuple(s) for s in shapes]:
            allowed = " or ".join(_shape_text(batch, tuple(s)) for s in shapes)
            raise ValueError(f"{owner}: entry {name} must be {allowed}; got {list(value.shape)}.")
        if dtype is not None and not _dtype_ok(value.dtype, dtype):
            raise TypeError(f"{owner}: entry {name} must have {_dtype_text(dtype)}; got {value.dtype}.")
        if device is not None and value.device != device:
            raise ValueError(
                f"{owner}: entry {name} is on {value.device}, the networks on {device}; "
                f"move the input with .to({str(device)!r})."
            )


def check_number(
    name: str,
    value: object,
    *,
    low: float | None = None,
    strict: bool = False,
    high: float | None = None,
    high_strict: bool = True,
    integer: bool = False,
) -> None:
    """Check one numeric setting: its type, finiteness and range.

    Args:
        name (str): The option, as the user writes it.
        value: Its value.
        low (float, optional): Lower bound. ``strict`` excludes it.
        high (float, optional): Upper bound. ``high_strict`` (default) excludes it.
        integer (bool, optional): Require an ``int`` (``bool`` is refused).

    Raises:
        TypeError: not a (finite) number of the right kind.
        ValueError: out of range (NaN is out of every range).

    Examples:
        >>> check_number("lr", float("nan"), low=0, strict=True)
        Traceback (most recent call last):
        ...
        ValueError: lr must be > 0, got nan.
    """
    kind = "an int" if integer else "a number"
    if isinstance(value, bool) or not isinstance(value, int if integer else (int, float)):
        raise TypeError(f"{name} must be {kind}, got {value!r} ({type(value).__name__}).")
    bounds = []
    if low is not None:
        bounds.append((f"> {low}" if strict else f">= {low}", value > low if strict else value >= low))
    if high is not None:
        bounds.append((f"< {high}" if high_strict else f"<= {high}", value < high if high_strict else value <= high))
    for text, ok in bounds:
        if not ok:
            raise ValueError(f"{name} must be {text}, got {value}.")
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}.")


def check_fields(config, prefix: str | None = None) -> None:
    """Check every field of a dataclass against its annotation (``int``, ``float``, ``bool``, ``str``).

    ``int`` refuses ``bool`` and floats, ``float`` accepts ints and refuses NaN and
    inf, and ``tuple[int, ...]`` needs positive ints. Other annotations are left alone.

    Args:
        config: A dataclass instance.
        prefix (str, optional): What the messages put before a field's name: the
            class name when ``None`` (``R2DreamerConfig.lr``), the recipe path
            otherwise (``train.steps``; ``""``: the name alone).

    Examples:
        >>> from torchrl_r2.training import TrainSettings
        >>> TrainSettings(steps="1000")
        Traceback (most recent call last):
        ...
        TypeError: train.steps must be an int, got '1000' (str).
    """
    owner = type(config).__name__ if prefix is None else prefix
    for field in dataclasses.fields(config):
        value, annotation = getattr(config, field.name), str(field.type)
        name = f"{owner}.{field.name}" if owner else field.name
        if annotation == "int":
            check_number(name, value, integer=True)
        elif annotation == "float":
            check_number(name, value)
        elif annotation in ("bool", "str"):
            if type(value).__name__ != annotation:
                raise TypeError(f"{name} must be a {annotation}, got {value!r} ({type(value).__name__}).")
        elif annotation == "tuple[int, ...]":
            if not isinstance(value, tuple) or not value:
                raise TypeError(f"{name} must be a non-empty tuple of ints, got {value!r}.")
            for item in value:
                check_number(f"{name} entry", item, integer=True, low=1)


def check_env_settings(image_size: object, action_repeat: object, time_limit: object, **positive: object) -> None:
    """Check the sizes every env of this package takes (DMC and Meta-World alike).

    Args:
        image_size: Must be a positive ``int``.
        action_repeat: Must be a positive ``int``.
        time_limit: Episode length in frames: an ``int`` of at least ``action_repeat``.
        **positive: Further settings that must be positive ``int`` s (e.g. ``shadow_size``).

    Raises:
        ValueError: naming the first bad setting and its value.

    Examples:
        >>> check_env_settings(64, 2, 1000)
        >>> check_env_settings(64, 2, 1)
        Traceback (most recent call last):
        ...
        ValueError: time_limit must be an int >= action_repeat (2) frames; got 1.
    """
    for name, value in {"image_size": image_size, "action_repeat": action_repeat, **positive}.items():
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be a positive int; got {value!r}.")
    if isinstance(time_limit, bool) or not isinstance(time_limit, int) or time_limit < action_repeat:
        raise ValueError(f"time_limit must be an int >= action_repeat ({action_repeat}) frames; got {time_limit!r}.")


def check_positive_int(name: str, value: object) -> None:
    """Raise ``ValueError`` unless ``value`` is an ``int`` >= 1 (``bool`` is refused).

    Examples:
        >>> check_positive_int("depth", 0)
        Traceback (most recent call last):
        ...
        ValueError: depth must be a positive int, got 0.
    """
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be a positive int, got {value!r}.")


def check_conv_args(depth: int, mults: Sequence[int], kernel_size: int, norm_eps: float) -> None:
    """Check the arguments the image encoder and decoder share.

    Args:
        depth (int): Channels of the first stage (``>= 1``).
        mults (sequence of int): Stage multipliers (at least one, each ``>= 1``).
        kernel_size (int): A positive odd kernel size.
        norm_eps (float): RMSNorm epsilon (``> 0``).

    Examples:
        >>> check_conv_args(16, (1, 2), kernel_size=4, norm_eps=1e-3)
        Traceback (most recent call last):
        ...
        ValueError: kernel_size must be a positive odd int, got 4.
    """
    check_positive_int("depth", depth)
    odd = isinstance(kernel_size, int) and not isinstance(kernel_size, bool) and kernel_size % 2
    if not odd or kernel_size < 1:
        raise ValueError(f"kernel_size must be a positive odd int, got {kernel_size!r}.")
    if len(mults) == 0:
        raise ValueError("mults must hold at least one stage multiplier, got an empty sequence.")
    for mult in mults:
        check_positive_int("every entry of mults", mult)
    if not norm_eps > 0:
        raise ValueError(f"norm_eps must be > 0, got {norm_eps!r}.")


def check_image_size(name: str, height: int, width: int, num_stages: int) -> None:
    """Check that ``num_stages`` halvings (one per conv stage) divide the image exactly.

    Examples:
        >>> check_image_size("image_shape", 64, 60, num_stages=4)
        Traceback (most recent call last):
        ...
        ValueError: image_shape: height and width must be divisible by 2 ** len(mults) = 16, got 64x60.
    """
    factor = 2**num_stages
    if height % factor or width % factor:
        raise ValueError(
            f"{name}: height and width must be divisible by 2 ** len(mults) = {factor}, got {height}x{width}."
        )


def check_registration(
    entry: Any,
    kind: type,
    registered: Mapping[str, Any],
    *,
    replace: bool,
    noun: str,
    label: str,
    callables: Sequence[str],
) -> None:
    """The checks every registry of the package (methods, suites) runs before it adds ``entry`` under ``entry.name``.

    Args:
        entry: The new entry (a dataclass with a ``name``).
        kind (type): The class entries must be.
        registered (Mapping): The registry so far.
        replace (bool): Whether a taken name may be replaced.
        noun (str): What an entry is called in messages (``"method"``, ``"suite"``).
        label (str): How messages name the entry, a format string of its name (``"suite {!r}"``).
        callables (sequence of str): The entry's fields that must be callable or ``None``.

    Raises:
        TypeError: ``entry`` is not a ``kind``, or a field of ``callables`` is not callable.
        ValueError: an empty name, or a taken one without ``replace``.

    Examples:
        >>> from torchrl_r2.envs import SUITES, Suite
        >>> check_registration(SUITES["dmc"], Suite, SUITES, replace=False, noun="suite",
        ...                    label="suite {!r}", callables=("build",))
        Traceback (most recent call last):
        ...
        ValueError: suite 'dmc' is already registered; pass replace=True to replace it.
    """
    if not isinstance(entry, kind):
        raise TypeError(f"register_{noun} takes a {kind.__name__}, got {type(entry).__name__}.")
    if not isinstance(entry.name, str) or not entry.name:
        raise ValueError(f"a {noun} needs a non-empty str name, got {entry.name!r}.")
    name = label.format(entry.name)
    if entry.name in registered and not replace:
        raise ValueError(f"{name} is already registered; pass replace=True to replace it.")
    for field in callables:
        value = getattr(entry, field)
        if value is not None and not callable(value):
            raise TypeError(f"{name}: {field} must be callable, got {type(value).__name__}.")
