"""A registry of named entries: the one way the package keeps a table that grows by registration.

:class:`Registry` serves the representation methods (:data:`torchrl_r2.methods.METHODS`),
the environment suites (:data:`torchrl_r2.envs.SUITES`) and the collection modes
(:data:`torchrl_r2.training.collection_modes.COLLECTION_MODES`). It is a read-only
:class:`~collections.abc.Mapping` from names to entries in registration order;
:meth:`Registry.register` is the only way in, and checks each entry first (its class,
its name, the fields that must be callable, and the registry's own rule). An unknown
name raises one ``ValueError`` that lists the registered names.

This module imports nothing of the package.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Generic, TypeVar

__all__ = ["Registry"]

T = TypeVar("T")


class Registry(Mapping[str, T], Generic[T]):
    """Entries of one kind by their ``name``, in registration order (read-only but for :meth:`register`).

    Args:
        kind (type): The class every entry must be; an entry has a non-empty str ``name``.
        label (str): How messages name an entry, a format string of its name
            (``"suite {!r}"``, ``"model.method={!r}"``).
        callables (sequence of str, optional): The entry's fields that must be callable
            (or ``None``). Defaults to ``()``.
        check (callable, optional): ``check(entry, registry)``, the registry's own rule,
            run before an entry is added; it raises to refuse the entry. Defaults to ``None``.

    Examples:
        >>> from dataclasses import dataclass
        >>> @dataclass(frozen=True)
        ... class Tool:
        ...     name: str
        ...     run: object = None
        >>> tools = Registry(Tool, label="tool {!r}", callables=("run",))
        >>> hammer = tools.register(Tool("hammer", print))
        >>> tools["hammer"] is hammer, list(tools), tools
        (True, ['hammer'], ('hammer',))
        >>> tools.get("saw")
        Traceback (most recent call last):
        ...
        ValueError: tool 'saw' is unknown; choose one of ('hammer',).
        >>> tools.register(Tool("hammer"))
        Traceback (most recent call last):
        ...
        ValueError: tool 'hammer' is already registered; pass replace=True to replace it.
        >>> tools.unregister("hammer") is hammer, len(tools)
        (True, 0)
    """

    def __init__(
        self,
        kind: type[T],
        *,
        label: str,
        callables: Sequence[str] = (),
        check: Callable[[T, Registry[T]], None] | None = None,
    ):
        self.kind = kind
        self.label = label
        self.callables = tuple(callables)
        self._check = check
        self._entries: dict[str, T] = {}

    def __getitem__(self, name: str) -> T:
        return self._entries[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def __repr__(self) -> str:
        return repr(tuple(self._entries))

    def names(self) -> tuple[str, ...]:
        """The registered names, in registration order."""
        return tuple(self._entries)

    def get(self, name: str) -> T:  # noqa: D417  (Mapping.get's default is refused: a name must be known)
        """The entry registered as ``name``; an unknown name raises ``ValueError`` listing the registered ones."""
        entry = self._entries.get(name) if isinstance(name, str) else None
        if entry is None:
            raise ValueError(f"{self.label.format(name)} is unknown; choose one of {self.names()}.")
        return entry

    def register(self, entry: T, *, replace: bool = False) -> T:
        """Add ``entry`` under ``entry.name`` and return it.

        Args:
            entry: An instance of :attr:`kind`.
            replace (bool, optional): Allow replacing an entry of the same name.
                Defaults to ``False`` (a taken name raises ``ValueError``).

        Raises:
            TypeError: ``entry`` is not a :attr:`kind`, or a field of :attr:`callables` is not callable.
            ValueError: an empty name, a taken one without ``replace``, or what the registry's ``check`` refuses.
        """
        if not isinstance(entry, self.kind):
            raise TypeError(
                f"{self.label.format('...')}: an entry must be a {self.kind.__name__}, got {type(entry).__name__}."
            )
        if self._check is not None:
            self._check(entry, self)
        name = getattr(entry, "name", None)
        if not isinstance(name, str) or not name:
            raise ValueError(f"a {self.kind.__name__} needs a non-empty str name, got {name!r}.")
        label = self.label.format(name)
        if name in self._entries and not replace:
            raise ValueError(f"{label} is already registered; pass replace=True to replace it.")
        for field in self.callables:
            value = getattr(entry, field)
            if value is not None and not callable(value):
                raise TypeError(f"{label}: {field} must be callable, got {type(value).__name__}.")
        self._entries[name] = entry
        return entry

    def unregister(self, name: str) -> T:
        """Remove the entry registered as ``name`` and return it (an unknown name raises, as :meth:`get`)."""
        self.get(name)
        return self._entries.pop(name)
