"""One clear ``ImportError`` per suite whose simulator is an optional extra.

The suites import their simulators lazily (dm_control, metaworld, ...), and each
checks first that the package is installed, naming the extra that brings it.
"""

from __future__ import annotations

import importlib.util

__all__ = ["require_dm_control", "require_extra"]


def require_extra(module: str, extra: str, what: str) -> None:
    """Raise an ``ImportError`` naming ``extra`` when ``module`` is not installed.

    Args:
        module (str): The importable name, e.g. ``"dm_control"``.
        extra (str): The package extra that installs it, e.g. ``"dmc"``.
        what (str): What needs it, and the pinned packages, for the message.

    Examples:
        >>> require_extra("dm_control", "dmc", "torchrl_r2.envs.dmc needs dm_control and mujoco")
        >>> require_extra("no_such_sim", "sim", "this needs no_such_sim")
        Traceback (most recent call last):
        ...
        ImportError: this needs no_such_sim; install the 'sim' extra: pip install 'torchrl-r2[sim]'
    """
    if importlib.util.find_spec(module) is None:
        raise ImportError(f"{what}; install the {extra!r} extra: pip install 'torchrl-r2[{extra}]'")


def require_dm_control() -> None:
    """The ``dmc`` extra's check, shared by the DMC and DMC-Subtle suites.

    Examples:
        >>> require_dm_control()  # dm_control is installed: nothing happens
    """
    require_extra("dm_control", "dmc", "torchrl_r2.envs.dmc needs dm_control and mujoco")
