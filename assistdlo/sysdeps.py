"""Imports of the dependencies that load system libraries, with one clear error each.

open3d needs Debian's ``libusb-1.0-0`` and ``libgomp1``; MuJoCo's offscreen rendering needs
``libosmesa6``. When such a library is missing, the import fails deep inside the package
with a loader message (``libusb-1.0.so.0: cannot open shared object file``). :func:`require`
turns that into one :class:`~assistdlo.errors.SystemLibraryMissing` naming the library, the
package that provides it and ``make sysdeps``; a Python package that is not installed at all
is a :class:`~assistdlo.errors.BackendUnavailable` naming the ``pip install``.

>>> o3d = require("open3d")  # doctest: +SKIP
"""

from __future__ import annotations

import importlib
import re
from types import ModuleType

from assistdlo.errors import BackendUnavailable, SystemLibraryMissing

__all__ = ["SYSTEM_PACKAGES", "missing_library", "open3d", "require"]

#: shared library (soname prefix) -> the Debian/Ubuntu package of .ci/apt-packages.txt
SYSTEM_PACKAGES: dict[str, str] = {
    "libusb-1.0.so": "libusb-1.0-0",
    "libgomp.so": "libgomp1",
    "libOSMesa.so": "libosmesa6",
    "libGL.so": "libgl1",
}

#: how to install each Python package of ours that loads system libraries
_PIP_HINTS: dict[str, str] = {
    "open3d": "pip install open3d-cpu (x86_64) or open3d, or 'make install'",
    "mujoco": "pip install mujoco, or 'make install'",
}

_SONAME = re.compile(r"(lib[\w+-]+(?:[.-][\w+]+)*?\.so(?:\.\d+)*)")


def missing_library(err: BaseException) -> str | None:
    """The shared library a failed import could not load, or None when it is another failure.

    Recognises the dynamic loader's messages (``cannot open shared object file``,
    ``file too short``, ``wrong ELF class``, ...), which name the library first.
    """
    text = str(err)
    if ".so" not in text:
        return None
    match = _SONAME.search(text)
    return match.group(1) if match else None


def _package_of(library: str) -> str | None:
    return next((pkg for prefix, pkg in SYSTEM_PACKAGES.items() if library.startswith(prefix)), None)


def require(module: str) -> ModuleType:
    """Import ``module``; a missing system library or package is one AssistDLOError.

    Raises
    ------
    SystemLibraryMissing
        The package is installed but the loader cannot load a system library it needs.
    BackendUnavailable
        The package is not installed.
    """
    try:
        return importlib.import_module(module)
    except (ImportError, OSError) as err:
        library = missing_library(err)
        if library is not None:
            package = _package_of(library)
            install = (f"install the Debian/Ubuntu package {package} with 'sudo make sysdeps' "
                       f"(or: sudo apt-get install -y {package})" if package else
                       "install the system package that provides it ('sudo make sysdeps' "
                       "installs those AssistDLO knows)")
            raise SystemLibraryMissing(
                f"{module} cannot load the system library {library}: {install}") from err
        if isinstance(err, ModuleNotFoundError) and (err.name or "").split(".")[0] == module:
            hint = _PIP_HINTS.get(module, f"pip install {module}")
            raise BackendUnavailable(f"{module} is not installed: {hint}") from err
        raise BackendUnavailable(f"{module} is installed but fails to import: {err}") from err


def open3d() -> ModuleType:
    """The ``open3d`` module (imported on first use: it costs about a second)."""
    return require("open3d")
