"""Issue 15's targets on the real labelled cable photos (``../shared/data/mbest``; skipped when absent).

Every 6th photo (10 of 60, all three scene kinds) keeps the test to a few
seconds; ``benchmarks/perception_real.py`` gives the numbers on all 60. The
evaluation is the benchmark's own (:func:`evaluate`, :func:`summary`).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "mbest"
pytestmark = pytest.mark.skipif(not DATA.is_dir(), reason=f"{DATA} (development photos) is absent")


def _bench():
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "perception_real.py"
    spec = importlib.util.spec_from_file_location("perception_real", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_prompted_segmentation_traversal_and_crossings_meet_the_targets() -> None:
    bench = _bench()
    from assistdlo.perception.evaluate_real import list_images

    photos = list_images(DATA)[::6]
    assert len(photos) == 10
    s = bench.summary(bench.evaluate(photos, seed=0, with_baseline=False))
    assert s["segmentation_good_share"] >= 0.9, s
    assert s["traversal_median_coverage"] >= 0.8, s
    assert s["crossing_count_exact_share"] >= 0.8, s


def test_label_crossing_count_on_hand_counted_photos() -> None:
    # counted by eye on the label images: S1_img8 one self-crossing (an alpha loop); S3_img9 ten
    # (red-blue 4, blue-green 4, red-green 2); S1_img12 two self-crossings
    from assistdlo.perception.evaluate_real import label_crossings, load_labelled

    for name, n in (("S1_img8", 1), ("S3_img9", 10), ("S1_img12", 2)):
        assert label_crossings(load_labelled(DATA / f"{name}.jpg")[1]) == n, name
