"""Atomic file output (write to a temporary sibling, then rename over the target), and
:func:`read_toml`, the one reader of the TOML files a user hands in.

A reader never sees a half-written file, and an interrupted or failed write
leaves the previous file (or nothing) in place.

>>> from assistdlo.files import atomic_write_text
>>> import tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> atomic_write_text(d / "a.txt", "hello")
>>> (d / "a.txt").read_text()
'hello'
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import shutil
import sys
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from assistdlo.errors import ConfigError, InputError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["ATOMIC_TMP_RE", "atomic_path", "atomic_write_bytes", "atomic_write_files", "atomic_write_text",
           "disk_error", "prepare_target", "read_toml", "target_of"]


def read_toml(path: str | Path, what: str) -> dict[str, Any]:
    """The TOML document in ``path``; ``what`` names the file in errors (e.g. ``"design file"``).

    Raises
    ------
    ConfigError
        The file does not exist, cannot be read or is not valid TOML (naming the file).
    """
    p = Path(path)
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise ConfigError(f"{what} {str(p)!r} does not exist") from err
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise ConfigError(f"{what} {str(p)!r} could not be read as TOML: {err}") from err


@contextlib.contextmanager
def atomic_path(target: str | Path, *, suffix: str | None = None, is_dir: bool = False) -> Iterator[Path]:
    """Yield a temporary path next to ``target``; rename it to ``target`` on success.

    Use it for libraries that write to a path themselves (bag writers,
    ``savefig``). The temporary path does not exist when yielded (some writers
    refuse to overwrite). On an exception it is removed and ``target`` is
    untouched.

    Parameters
    ----------
    target : str or Path
        Final path.
    suffix : str, optional
        Suffix of the temporary name (defaults to the target's, so format
        detection by extension keeps working).
    is_dir : bool
        The writer creates a directory (e.g. a ROS 2 bag folder).
    """
    target = prepare_target(target, is_dir)
    suffix = target.suffix if suffix is None else suffix
    try:
        fd, name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=f".tmp{suffix}", dir=target.parent)
    except OSError as err:
        raise InputError(f"cannot write {str(target)!r}: cannot create a file in "
                         f"{str(target.parent)!r}: {err.strerror or err}") from err
    os.close(fd)
    tmp = Path(name)
    tmp.unlink()
    try:
        yield tmp
        if is_dir and target.exists():
            shutil.rmtree(target)
        os.replace(tmp, target)
    except BaseException:
        if tmp.is_dir():
            shutil.rmtree(tmp, ignore_errors=True)
        elif tmp.exists():
            tmp.unlink()
        raise


def prepare_target(target: str | Path, is_dir: bool = False) -> Path:
    """Check that ``target`` may be (re)written and create its folder; InputError otherwise.

    What :func:`atomic_path` does before it writes; for writers that name their
    own files (the session recorder's ``.partial``).
    """
    target = Path(target)
    _check_target(target, is_dir)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError) as err:
        raise InputError(
            f"cannot write {str(target)!r}: a part of its folder {str(target.parent)!r} is a file"
        ) from err
    except OSError as err:
        raise InputError(f"cannot write {str(target)!r}: cannot create its folder "
                         f"{str(target.parent)!r}: {err.strerror or err}") from err
    return target


def _check_target(target: Path, is_dir: bool) -> None:
    """Refuse targets whose replacement would destroy something that is not ours to replace."""
    if not target.exists():
        return
    if not is_dir and target.is_dir():
        raise InputError(f"cannot write file {str(target)!r}: it is an existing folder")
    if is_dir:
        if not target.is_dir():
            raise InputError(f"cannot write folder {str(target)!r}: it is an existing file")
        # Only a previous output of the same kind (a ROS 2 bag folder) is replaced.
        if any(target.iterdir()) and not (target / "metadata.yaml").exists():
            raise InputError(
                f"cannot write {str(target)!r}: it is a non-empty folder that is not a ROS 2 "
                "bag (no metadata.yaml); remove it or choose another path"
            )


_DISK_ERRORS = {errno.ENOSPC: "no space left on device (the disk is full)",
                errno.EDQUOT: "disk quota exceeded", errno.EROFS: "the file system is read-only",
                errno.EFBIG: "the file is too large for the file system",
                errno.EACCES: "permission denied", errno.EPERM: "permission denied",
                errno.EIO: "input/output error"}


#: the names :func:`atomic_path` gives its temporaries: ``.<target name>.<8 random>.tmp<suffix>``
ATOMIC_TMP_RE = re.compile(r"^\.(?P<name>.+)\.[A-Za-z0-9_]{8}\.tmp(\.[^/]*)?$")


def target_of(path: str | Path) -> Path:
    """The final path an :func:`atomic_path` temporary stands for (other paths unchanged)."""
    path = Path(path)
    m = ATOMIC_TMP_RE.match(path.name)
    return path.with_name(m.group("name")) if m else path


def disk_error(target: str | Path, err: OSError, kept: str | Path | None = None) -> InputError:
    """One clear :class:`InputError` for an ``OSError`` while writing ``target``.

    ``kept`` names a partial file that was deliberately left in place (a
    recording's ``.partial``); otherwise the message says the partial output
    was removed (what :func:`atomic_path` does).
    """
    target = target_of(target)  # name the file the user asked for, not its hidden temporary
    reason = _DISK_ERRORS.get(err.errno or -1) or err.strerror or str(err)
    tail = (f"; what was written so far is kept in {str(kept)!r}" if kept is not None
            else "; the partial output was removed")
    return InputError(f"cannot write {str(target)!r}: {reason} [errno {err.errno}]{tail}")


def atomic_write_bytes(target: str | Path, data: bytes) -> None:
    """Write ``data`` to ``target`` atomically (fsync'd temp file + rename).

    A failed write (full disk, quota) is an :class:`InputError` naming ``target``;
    nothing is left behind.
    """
    try:
        with atomic_path(target) as tmp:
            with open(tmp, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
    except InputError:
        raise
    except OSError as err:
        raise disk_error(target, err) from err


def atomic_write_files(files: Sequence[tuple[str | Path, bytes]]) -> None:
    """Write several files atomically, in order, as a group: all of them or none.

    Each file is written with :func:`atomic_write_bytes`; when one fails, the
    ones already written are removed. Put the file that lists the others (an
    index) last, so no index ever names a file that is missing.
    """
    written: list[Path] = []
    try:
        for target, data in files:
            atomic_write_bytes(target, data)
            written.append(Path(target))
    except BaseException:
        for path in written:
            path.unlink(missing_ok=True)
        raise


def atomic_write_text(target: str | Path, text: str, encoding: str = "utf-8") -> None:
    """Write ``text`` to ``target`` atomically."""
    atomic_write_bytes(target, text.encode(encoding))
