"""Benchmark: synthetic RGB-D rendering (assistdlo.sim.scene.render).

Prints the median and p99 wall time per rendered frame for a left wrist camera, the
right wrist camera and the fixed main camera, at 640x360 and 1280x720, for each rope
shape, plus scene generation time. Baseline in the same run: a bare full-frame numpy
pass (ray directions -> table-plane depth -> uint16), i.e. the cost floor of any
per-pixel renderer, reported as a ratio.

Run: ``.venv/bin/python benchmarks/sim_render.py [--runs N]``
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core, as the issue asks

import argparse  # noqa: E402
import functools  # noqa: E402
import time  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from assistdlo.sim.scene import (  # noqa: E402
    SHAPES,
    default_ee_poses,
    intrinsics,
    main_camera_pose,
    make_scene,
    render,
    wrist_camera_pose,
)


def _times(fn, runs: int) -> tuple[np.ndarray, np.ndarray]:
    """Wall and CPU (process) times in ms of ``runs`` calls after one warm-up call."""
    fn()  # warm-up (ray-grid cache, imports)
    wall, cpu = [], []
    for _ in range(runs):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return np.asarray(wall) * 1e3, np.asarray(cpu) * 1e3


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
    cv2.setNumThreads(1)
    print(f"sim_render: {args.runs} runs per cell, one thread, wall-clock ms "
          f"(CPU ms in brackets: less disturbed by other load on the machine)")
    wall, cpu = _times(functools.partial(make_scene, "Blue", "knot", seed=0), max(3, args.runs // 3))
    print(f"make_scene(knot): median {np.median(wall):.1f} ms [{np.median(cpu):.1f}]")
    for width, height in ((640, 360), (1280, 720)):
        K = intrinsics(width, height)
        print(f"\n{width}x{height}: median / p99 per frame")
        for shape in SHAPES:
            sc = make_scene("Blue", shape, seed=0)
            ee = default_ee_poses(sc)
            cams = {"left": wrist_camera_pose(ee["left"]), "right": wrist_camera_pose(ee["right"]),
                    "main": main_camera_pose(sc)}
            cells = []
            for name, T in cams.items():
                job = functools.partial(render, sc, T, K, width=width, height=height)
                wall, cpu = _times(job, args.runs)
                cells.append(f"{name} {np.median(wall):6.1f} / {np.percentile(wall, 99):6.1f}"
                             f" [{np.median(cpu):5.1f}]")
            print(f"  {shape:9s} " + "   ".join(cells))
        T = cams["left"]
        bw, bc = _times(functools.partial(_baseline, K, width, height, T), args.runs)
        fw, fc = _times(functools.partial(render, sc, T, K, width=width, height=height), args.runs)
        print(f"  baseline (bare per-pixel plane pass): median {np.median(bw):.1f} ms "
              f"[{np.median(bc):.1f}]; render / baseline = {np.median(fw) / np.median(bw):.1f}x "
              f"[{np.median(fc) / np.median(bc):.1f}x]")


if __name__ == "__main__":
    main()
