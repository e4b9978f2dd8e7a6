"""Regenerate the bundled study reconstruction: ``python data/study/make_study.py [--check]``.

Writes ``trials.csv`` and ``survey.csv`` next to this script from
:func:`assistdlo.analysis.reconstruct.build_study` (seeded, deterministic) and
prints how many published targets the result reproduces. ``--check`` compares the
regenerated tables with the committed files instead of writing them.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from assistdlo.analysis.reconstruct import build_study, check_targets, to_csv_text

HERE = Path(__file__).resolve().parent


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare with the committed CSV files")
    args = ap.parse_args()
    from importlib.metadata import version

    print("numpy {} scipy {} pandas {} (the committed files match requirements.lock's)".format(
        *(version(n) for n in ("numpy", "scipy", "pandas"))))
    trials, survey = build_study()
    report = check_targets(trials, survey)
    print(f"{int(report['agrees'].sum())}/{len(report)} published targets reproduced")
    texts = {"trials.csv": to_csv_text(trials), "survey.csv": to_csv_text(survey)}
    if args.check:
        same = all((HERE / n).read_text(encoding="utf-8") == t for n, t in texts.items())
        print("committed files are up to date" if same else "committed files differ")
        return 0 if same else 1
    from assistdlo.files import atomic_write_text

    for name, text in texts.items():
        atomic_write_text(HERE / name, text)
        print(f"wrote {HERE / name}")
    return 0 if bool(report["agrees"].all()) else 1


if __name__ == "__main__":
    sys.exit(main())
