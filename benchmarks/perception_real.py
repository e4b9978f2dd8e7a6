"""Accuracy and cost of prompted perception on real labelled cable photos (the mBEST set).

Run::

    .venv/bin/python benchmarks/perception_real.py                # all photos
    .venv/bin/python benchmarks/perception_real.py --every 4      # every 4th photo
    .venv/bin/python benchmarks/perception_real.py --data DIR     # another labelled folder

For every cord of every photo, 4 prompts are drawn (seed 0) on the cord's label
skeleton and :func:`~assistdlo.perception.single.perceive_image` is run with
them. Printed (issue 15 targets in brackets):

* segmentation: share of cords with >= 90 % of trace nodes within 3 px of the
  cord's skeleton *and* >= 90 % of the skeleton within 3 px of a node [>= 90 %];
* traversal: median share of the skeleton within 3 px of the ordered path [>= 80 %];
* crossings: share of photos whose perceived crossing count (the foreground's
  traversal, unprompted) equals the count from the labels [>= 80 %];
* the same scores for the previous approach (colour model AND ``B(I)``, the
  longest geodesic path) as the baseline, from the same run;
* median time per photo of both.

The photos are read from ``../shared/data/mbest`` (never copied into the repository).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from assistdlo.params import load_params
from assistdlo.perception.evaluate_real import (
    label_crossings,
    label_skeleton,
    list_images,
    load_labelled,
    sample_prompts,
    score_cord,
)
from assistdlo.perception.mask import clean_mask, hsv_otsu_mask, refine_mask
from assistdlo.perception.segment import ColourModelSegmenter
from assistdlo.perception.single import perceive_image
from assistdlo.perception.trace import extract_trace

DEFAULT_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "mbest"


def baseline(rgb, prompts, pp):
    """The previous prompted pipeline: colour model AND B(I), cleaned, Voronoi trace."""
    seg = ColourModelSegmenter.from_rgb(rgb, prompts, params=pp)
    m = clean_mask(refine_mask(seg.segment(rgb), hsv_otsu_mask(rgb, pp, seg.rope_hsv)), pp)
    return extract_trace(m, pp)


def evaluate(photos: list[Path], seed: int = 0, n_prompts: int = 4, with_baseline: bool = True) -> dict:
    """Scores of every cord and photo (see the module doc); returns a dict of lists."""
    pp = load_params().perception
    rng = np.random.default_rng(seed)
    out: dict[str, list] = {k: [] for k in (
        "name", "cord", "precision", "recall", "coverage", "good", "base_precision", "base_recall",
        "base_coverage", "base_good", "t_s", "base_t_s")}
    cross: dict[str, list] = {"name": [], "label": [], "perceived": [], "t_s": []}
    for photo in photos:
        rgb, lab = load_labelled(photo)
        for k in [int(k) for k in np.unique(lab) if k != 0]:
            sk = label_skeleton(lab, k)
            prompts = sample_prompts(sk, n_prompts, rng)
            t0 = time.perf_counter()
            res = perceive_image(rgb, pp, prompts_xy=prompts)
            t1 = time.perf_counter()
            tr = res.trace
            path = tr.nodes_px[tr.path] if len(tr.path) else np.zeros((0, 2))
            sc = score_cord(tr.nodes_px, path, sk)
            out["name"].append(photo.stem)
            out["cord"].append(k)
            out["precision"].append(sc.precision)
            out["recall"].append(sc.recall)
            out["coverage"].append(sc.coverage)
            out["good"].append(sc.good)
            out["t_s"].append(t1 - t0)
            if with_baseline:
                t2 = time.perf_counter()
                bt = baseline(rgb, prompts, pp)
                t3 = time.perf_counter()
                bpath = bt.nodes_px[bt.path] if len(bt.path) else np.zeros((0, 2))
                bs = score_cord(bt.nodes_px, bpath, sk)
                out["base_precision"].append(bs.precision)
                out["base_recall"].append(bs.recall)
                out["base_coverage"].append(bs.coverage)
                out["base_good"].append(bs.good)
                out["base_t_s"].append(t3 - t2)
        t0 = time.perf_counter()
        scene = perceive_image(rgb, pp)
        cross["t_s"].append(time.perf_counter() - t0)
        cross["name"].append(photo.stem)
        cross["label"].append(label_crossings(lab))
        cross["perceived"].append(len(scene.crossings))
    return {"cords": out, "crossings": cross}


def summary(res: dict) -> dict[str, float]:
    """The issue's three numbers (and the baseline's) from :func:`evaluate`'s result."""
    c, x = res["cords"], res["crossings"]
    s = {
        "cords": len(c["good"]),
        "photos": len(x["label"]),
        "segmentation_good_share": float(np.mean(c["good"])),
        "median_precision": float(np.median(c["precision"])),
        "median_recall": float(np.median(c["recall"])),
        "traversal_median_coverage": float(np.median(c["coverage"])),
        "crossing_count_exact_share": float(np.mean(np.equal(x["label"], x["perceived"]))),
        "median_ms_per_cord": 1e3 * float(np.median(c["t_s"])),
        "median_ms_per_scene": 1e3 * float(np.median(x["t_s"])),
    }
    if c["base_good"]:
        s |= {
            "baseline_segmentation_good_share": float(np.mean(c["base_good"])),
            "baseline_traversal_median_coverage": float(np.median(c["base_coverage"])),
            "baseline_median_ms_per_cord": 1e3 * float(np.median(c["base_t_s"])),
        }
    return s


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--every", type=int, default=1, help="use every n-th photo (default all)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-baseline", action="store_true")
    ap.add_argument("--verbose", action="store_true", help="one line per cord and photo")
    a = ap.parse_args(argv)
    photos = list_images(a.data)[:: max(1, a.every)]
    if not photos:
        print(f"no labelled photos in {a.data}", file=sys.stderr)
        return 1
    res = evaluate(photos, a.seed, with_baseline=not a.no_baseline)
    if a.verbose:
        c = res["cords"]
        for i in range(len(c["name"])):
            print(f"{c['name'][i]:>10} cord {c['cord'][i]}: P={c['precision'][i]:.3f} R={c['recall'][i]:.3f} "
                  f"cov={c['coverage'][i]:.3f}")
        x = res["crossings"]
        for n, lab, got in zip(x["name"], x["label"], x["perceived"], strict=True):
            print(f"{n:>10} crossings: labels {lab}, perceived {got}{'' if lab == got else '  <-'}")
    s = summary(res)
    print(f"{s['photos']} photos, {s['cords']} cords (prompts: 4 points on each cord's skeleton, seed {a.seed})")
    print(f"segmentation: {100 * s['segmentation_good_share']:.1f}% of cords with P>=0.9 and R>=0.9 "
          f"(target >= 90%; median P {s['median_precision']:.3f}, R {s['median_recall']:.3f})")
    print(f"traversal: median coverage of the ordered path {100 * s['traversal_median_coverage']:.1f}% "
          f"(target >= 80%)")
    print(f"crossings: count equals the labels' in {100 * s['crossing_count_exact_share']:.1f}% of photos "
          f"(target >= 80%)")
    print(f"time: {s['median_ms_per_cord']:.1f} ms per prompted cord, {s['median_ms_per_scene']:.1f} ms per "
          f"unprompted photo (median, 672x896)")
    if "baseline_segmentation_good_share" in s:
        print(f"baseline (colour AND B(I), geodesic path): segmentation "
              f"{100 * s['baseline_segmentation_good_share']:.1f}%, traversal "
              f"{100 * s['baseline_traversal_median_coverage']:.1f}%, "
              f"{s['baseline_median_ms_per_cord']:.1f} ms per cord; ratio new/baseline time "
              f"{s['median_ms_per_cord'] / s['baseline_median_ms_per_cord']:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
