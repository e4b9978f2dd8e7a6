"""``assistdlo-stats``: trial logs -> GEE / mixed models -> report (issue: study analysis)."""

from __future__ import annotations

import sys
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    print("assistdlo-stats: not yet implemented (study-analysis issue)", file=sys.stderr)
    return 2
