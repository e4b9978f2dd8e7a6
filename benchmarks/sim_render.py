"""Benchmark: synthetic RGB-D rendering (assistdlo.sim.scene.render).

Prints the median and p99 wall time per rendered frame for a left wrist camera, the
right wrist camera and the fixed main camera, at 640x360 and 1280x720, for each rope
shape, plus scene generation time. Baseline in the same run: a bare full-frame numpy
pass (ray directions -> table-plane depth -> uint16), i.e. the cost floor of any
per-pixel renderer, reported as a ratio.

Run: ``.venv/bin/python benchmarks/sim_render.py [--runs N]``
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from assistdlo.sim.scene import (
    SHAPES,
    default_ee_poses,
    intrinsics,
    main_camera_pose,
    make_scene,
    render,
    wrist_camera_pose,
)


def _times(fn, runs: int) -> np.ndarray:
    fn()  # warm-up (ray-grid cache, imports)
    out = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return np.asarray(out) * 1e3


def _baseline(K: np.ndarray, width: int, height: int, T: np.ndarray) -> None:
    """Cost floor: per-pixel rays, plane depth, quantise."""
    uu, vv = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    d = np.linalg.inv(K) @ np.stack([uu.ravel(), vv.ravel(), np.ones(uu.size)])
    D = T[:3, :3] @ d
    t = (0.0 - T[2, 3]) / D[2]
    np.clip(np.rint(t * 1000.0), 0, 65535).astype(np.uint16)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=15)
    args = ap.parse_args()
    gen = _times(lambda: make_scene("Blue", "knot", seed=0), max(3, args.runs // 3))
    print(f"make_scene (knot): median {np.median(gen):.1f} ms")
    for width, height in ((640, 360), (1280, 720)):
        K = intrinsics(width, height)
        print(f"\n{width}x{height}  (ms per frame: median / p99)")
        for shape in SHAPES:
            sc = make_scene("Blue", shape, seed=0)
            ee = default_ee_poses(sc)
            cams = {"left": wrist_camera_pose(ee["left"]), "right": wrist_camera_pose(ee["right"]),
                    "main": main_camera_pose(sc)}
            cells = []
            for name, T in cams.items():
                t = _times(lambda T=T: render(sc, T, K, width=width, height=height), args.runs)
                cells.append(f"{name} {np.median(t):6.1f} / {np.percentile(t, 99):6.1f}")
            print(f"  {shape:9s} " + "   ".join(cells))
        T = cams["left"]
        base = _times(lambda T=T: _baseline(K, width, height, T), args.runs)
        full = _times(lambda T=T: render(sc, T, K, width=width, height=height), args.runs)
        print(f"  baseline (bare per-pixel plane pass) median {np.median(base):.1f} ms; "
              f"render/baseline = {np.median(full) / np.median(base):.1f}x")


if __name__ == "__main__":
    main()
