"""``set_keys`` that answers a wrong key name with one line.

TorchRL's :meth:`LossModule.set_keys` rejects an unknown name by printing the
whole ``__dataclass_fields__`` mapping of the loss's ``_AcceptedKeys``. Our losses
mix in :class:`AcceptedKeysMixin` instead: the same check and the same effect, and
an error of one line that names the key and lists the accepted names. A loss can
also refuse one of TorchRL's names with the reason (``_refused_keys``): a
decoder-free loss has no ``reco_pixels`` to read.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

__all__ = ["AcceptedKeysMixin"]


class AcceptedKeysMixin:
    """Mix into a ``LossModule`` (before it) for a one-line ``set_keys`` error.

    ``_refused_keys`` maps a key name the loss does not accept to the reason,
    which the error gives in place of the list.

    Examples:
        >>> from torchrl_r2.objectives import BarlowTwinsLoss
        >>> BarlowTwinsLoss().set_keys(projectoin="k")
        Traceback (most recent call last):
        ...
        ValueError: BarlowTwinsLoss.set_keys: unknown key 'projectoin'; the accepted keys are projection, target.
    """

    _refused_keys: ClassVar[dict[str, str]] = {}

    def set_keys(self, **kwargs) -> None:
        """Set tensordict key names (``None`` restores a default), as TorchRL's ``set_keys``."""
        accepted = [field.name for field in dataclasses.fields(self._AcceptedKeys)]
        for name in kwargs:
            if name in self._refused_keys:
                raise ValueError(f"{type(self).__name__}.set_keys: {name!r} {self._refused_keys[name]}")
            if name not in accepted:
                raise ValueError(
                    f"{type(self).__name__}.set_keys: unknown key {name!r}; the accepted keys are "
                    f"{', '.join(accepted)}."
                )
        super().set_keys(**kwargs)
