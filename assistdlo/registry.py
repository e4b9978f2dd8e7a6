"""The one backend registry: named, lazily built, optional backends.

Used by every pluggable kind of component (QP solvers in
:mod:`assistdlo.assist.qp`, segmenters in :mod:`assistdlo.perception.segment`),
in the manner of qpsolvers' ``available_solvers``: each backend is registered
under a name with a factory and, when it needs an optional package, the
importable module it requires and how to install it. Nothing is imported at
registration; the factory may be a callable or a ``"module:attribute"`` string
resolved at :meth:`Registry.make` (so a heavy backend costs nothing until used).

Errors. An unregistered name is an :class:`~assistdlo.errors.InputError` (also
a ``ValueError``) listing the registered names; a registered backend whose
package is missing is a :class:`~assistdlo.errors.BackendUnavailable` (also an
``ImportError``) saying how to install it. Whether the package is present is
checked with ``importlib.util.find_spec`` (nothing is imported); a package that
is present but fails to import is the backend's own error to report.
"""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

from assistdlo.errors import BackendUnavailable, InputError, format_choices

__all__ = ["Backend", "Registry"]

T = TypeVar("T")


@dataclass(frozen=True)
class Backend(Generic[T]):
    """One registered backend.

    Attributes
    ----------
    name : str
    factory : callable or str
        ``factory(*args, **kw) -> T``, or ``"module:attribute"`` naming it.
    requires : str or None
        Importable module the backend needs (None: always available).
    install : str
        How to install ``requires`` (shown when it is missing).
    """

    name: str
    factory: Callable[..., T] | str
    requires: str | None = None
    install: str = ""

    def is_available(self) -> bool:
        """``requires`` can be found (without importing it)."""
        if self.requires is None:
            return True
        try:
            return importlib.util.find_spec(self.requires) is not None
        except (ImportError, ValueError):
            return False

    def resolve(self) -> Callable[..., T]:
        """The factory callable (importing ``"module:attribute"`` on first use)."""
        if callable(self.factory):
            return self.factory
        module, _, attr = self.factory.partition(":")
        return getattr(importlib.import_module(module), attr)


class Registry(Generic[T]):
    """Named backends of one kind (``kind`` names it in error messages, e.g. ``"QP solver"``)."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._backends: dict[str, Backend[T]] = {}

    def register(
        self, name: str, factory: Callable[..., T] | str, *, requires: str | None = None, install: str = "",
    ) -> None:
        """Register ``factory`` under ``name`` (replacing a backend of that name).

        Parameters
        ----------
        name : str
        factory : callable or str
            ``factory(*args, **kw)`` builds the backend; a ``"module:attribute"``
            string is imported only when the backend is made.
        requires : str, optional
            Importable module the backend needs.
        install : str, optional
            How to install ``requires``; default ``pip install <requires>``.
        """
        if not isinstance(name, str) or not name:
            raise InputError(f"{self.kind} registration needs a non-empty name, got {name!r}")
        if not (callable(factory) or (isinstance(factory, str) and ":" in factory)):
            raise InputError(
                f"{self.kind} {name!r}: factory must be a callable or a 'module:attribute' string, got {factory!r}"
            )
        hint = install or (f"pip install {requires}" if requires else "")
        self._backends[name] = Backend(name, factory, requires, hint)

    def unregister(self, name: str) -> None:
        """Remove ``name`` (no error when absent)."""
        self._backends.pop(name, None)

    def names(self) -> list[str]:
        """Every registered name, usable or not, sorted."""
        return sorted(self._backends)

    def available(self) -> list[str]:
        """Registered names whose required package can be imported, sorted."""
        return [n for n in self.names() if self._backends[n].is_available()]

    def __contains__(self, name: object) -> bool:
        return name in self._backends

    def get(self, name: str) -> Backend[T]:
        """The registered backend ``name``; an :class:`InputError` listing the names when unknown."""
        backend = self._backends.get(name)
        if backend is None:
            raise InputError(f"{self.kind} {name!r} is not registered; choose {format_choices(self.names())}")
        return backend

    def make(self, name: str, *args: object, **kw: object) -> T:
        """Build the backend ``name`` with ``factory(*args, **kw)``.

        Raises
        ------
        InputError
            ``name`` is not registered (the message lists the registered names).
        BackendUnavailable
            The backend's package is not installed (the message says how to install it).
        """
        backend = self.get(name)
        if not backend.is_available():
            raise BackendUnavailable(
                f"{self.kind} {name!r} needs the Python package {backend.requires!r}, which is not "
                f"installed: {backend.install}"
            )
        return backend.resolve()(*args, **kw)
