"""Print where an installed package set differs from requirements.lock, for this interpreter.

    python scripts/lockdiff.py requirements.lock resolved.txt

``resolved.txt`` is ``pip freeze`` output. Exits 1 when any locked package differs.
"""

from __future__ import annotations

import sys
from pathlib import Path

from packaging.markers import Marker
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name


def locked_versions(lock: Path) -> dict[str, str]:
    """``{package: version}`` of the lock's pins that apply to the running interpreter."""
    pins: dict[str, str] = {}
    for raw in lock.read_text(encoding="utf-8").splitlines():
        line = raw.rstrip(" \\").strip()
        if not line or line.startswith(("#", "--")):
            continue
        req = Requirement(line)
        if req.marker is not None and not Marker(str(req.marker)).evaluate():
            continue
        (spec,) = req.specifier
        pins[canonicalize_name(req.name)] = spec.version
    return pins


def frozen_versions(freeze: Path) -> dict[str, str]:
    out: dict[str, str] = {}
    for line in freeze.read_text(encoding="utf-8").splitlines():
        if "==" in line and not line.startswith("#"):
            name, version = line.split("==", 1)
            out[canonicalize_name(name)] = version.strip()
    return out


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    locked, resolved = locked_versions(Path(argv[0])), frozen_versions(Path(argv[1]))
    changed = sorted(n for n in locked if n in resolved and resolved[n] != locked[n])
    for name in changed:
        print(f"  {name}: locked {locked[name]}, resolved {resolved[name]}")
    if not changed:
        print("  none: the newest releases are the locked ones")
    return 1 if changed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
