"""Perception timing (one core) and accuracy on seeded synthetic scenes.

Run::

    .venv/bin/python benchmarks/perception.py            # timings + accuracy
    .venv/bin/python benchmarks/perception.py --quick    # fewer frames/repeats, no accuracy

Prints, at 640x360 and 1280x720, the median and p99 ms per frame of

* ``mask``: B(I) + S(I) (prompted colour model) + AND + clean-up,
* ``trace (voronoi)``: :func:`extract_trace` on the refined masks,
* ``trace (skeletonize)``: the baseline, scikit-image ``skeletonize`` + the
  identical graph pruning (:func:`~assistdlo.perception.skeleton.skeleton_trace`) on the same masks (and,
  for reference, the ``skeletonize`` call alone),
* ``traverse + confidence``: the ordered traversal through crossings (with
  over/under from depth) and the mask confidence (issue 15),
* ``per-camera full``: :meth:`CameraPipeline.process` (mask + trace +
  traversal + confidence + 3D), and ``per-camera w/o new``: the same steps
  without traversal and confidence (the cost before issue 15), as the baseline,
* ``per-camera instance``: the same with ``perception.instance_tracking`` (the
  foreground's strands on the previous mask and the colour model),

and the baseline/Voronoi ratio from the same run. CPU time (``thread_time``)
is reported next to wall time because a shared machine inflates wall time;
on a loaded machine CPU time is inflated too (cache and core sharing), so the
minimum is printed as well. Frames: both wrist views of
every rope colour x shape (seed 0). Targets at 640x360: per-camera <= 10 ms
(issue 15, one core), trace <= 2.5 ms (the perceive-once issue). Threads are pinned to one (OpenMP, BLAS, OpenCV).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import copy  # noqa: E402
import gc  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

cv2.setNumThreads(1)

from skimage.morphology import skeletonize  # noqa: E402

from assistdlo.params import load_params  # noqa: E402
from assistdlo.perception.instance import mask_confidence  # noqa: E402
from assistdlo.perception.pipeline import CameraPipeline  # noqa: E402
from assistdlo.perception.project import backproject, to_world  # noqa: E402
from assistdlo.perception.skeleton import skeleton_trace  # noqa: E402
from assistdlo.perception.trace import extract_trace  # noqa: E402
from assistdlo.perception.traverse import traverse  # noqa: E402
from assistdlo.sim import scene as sim  # noqa: E402
from assistdlo.sim.evaluate import evaluate_scene, reference_segmenter  # noqa: E402

ROPES = ("Blue", "Green", "Red", "Orange")
SHAPES = ("straight", "s_curve", "knot")


def frames(width: int, height: int, params, n_scenes: int):
    """Both wrist-camera frames of the first ``n_scenes`` rope x shape scenes (seed 0)."""
    sp = replace(params.sim, width_px=width, height_px=height)
    K = sim.intrinsics(width, height, sp.hfov_deg)
    out = []
    for rope, shape in [(r, s) for r in ROPES for s in SHAPES][:n_scenes]:
        sc = sim.make_scene(rope, shape, seed=0, params=sp)
        ee = sim.default_ee_poses(sc, sp)
        for cam in ("left", "right"):
            v = sim.render(sc, sim.wrist_camera_pose(ee[cam], sp), K, width=width, height=height,
                           camera=cam, seed=0, params=sp)
            out.append((rope, v.frame))
    return out


def timed(fn, repeats: int) -> list[tuple[float, float]]:
    """(wall ms, CPU ms) of ``repeats`` calls, after one warm-up call.

    CPU time (``time.thread_time``: this thread only, one thread in use) is what
    the step costs on an otherwise idle core; wall time also counts waiting for
    the core on a loaded machine. As in ``timeit``, the garbage collector is off
    while the calls run: a full collection of this process's large heap (tens of
    ms) would otherwise land in whichever step happens to cross its threshold.
    """
    fn()
    ts = []
    gc.disable()
    try:
        for _ in range(repeats):
            c0, t0 = time.thread_time(), time.perf_counter()
            fn()
            ts.append(((time.perf_counter() - t0) * 1e3, (time.thread_time() - c0) * 1e3))
    finally:
        gc.enable()
    return ts


def traverse_and_confidence(tr, M, depth_m, pp):
    """What CameraPipeline.process does after the trace: traversal, then the confidence on its width."""
    tv = traverse(tr, pp, depth_m=depth_m)
    return tv, mask_confidence(M, sum(tv.length_px(i) for i in range(len(tv.paths))), tv.width_px, pp)


def bench_resolution(width: int, height: int, params, segs, n_scenes: int, repeats: int) -> dict:
    fr = frames(width, height, params, n_scenes)
    res: dict[str, list[tuple[float, float]]] = {
        "mask": [], "trace (voronoi)": [], "trace (skeletonize)": [], "  skeletonize call only": [],
        "traverse + confidence": [], "per-camera full": [], "per-camera w/o new": [],
        "per-camera instance": [],
    }
    inst_pp = replace(params.perception, instance_tracking=True)
    nodes_v = nodes_s = 0
    for rope, frame in fr:
        pipe = CameraPipeline(frame.camera, params.perception, copy.deepcopy(segs[rope]))

        def mask(pipe=pipe, frame=frame):
            pipe.segmenter.reset()
            return pipe.mask(frame.rgb)

        def full(pipe=pipe, frame=frame):
            pipe.segmenter.reset()
            return pipe.process(frame)

        def before(pipe=pipe, frame=frame):
            pipe.segmenter.reset()
            m = pipe.mask(frame.rgb)
            tr = extract_trace(m, params.perception)
            pts, ok = backproject(tr.nodes_px, frame.depth_m, frame.K, params.perception, mask=m)
            return to_world(pts[ok], frame.T_world_camera)


        M = mask()
        res["mask"] += timed(mask, repeats)
        res["trace (voronoi)"] += timed(lambda M=M: extract_trace(M, params.perception), repeats)
        res["trace (skeletonize)"] += timed(lambda M=M: skeleton_trace(M, params.perception), repeats)
        res["  skeletonize call only"] += timed(lambda M=M: skeletonize(M), repeats)
        tr = extract_trace(M, params.perception)
        res["traverse + confidence"] += timed(
            lambda tr=tr, M=M, frame=frame: traverse_and_confidence(tr, M, frame.depth_m, params.perception),
            repeats,
        )
        res["per-camera full"] += timed(full, repeats)
        res["per-camera w/o new"] += timed(before, repeats)
        inst = CameraPipeline(frame.camera, inst_pp, copy.deepcopy(segs[rope]))
        inst.process(frame)  # the first frame re-detects; then each frame tracks the previous mask
        res["per-camera instance"] += timed(lambda inst=inst, frame=frame: inst.process(frame), repeats)
        nodes_v += len(extract_trace(M, params.perception).nodes_px)
        nodes_s += len(skeleton_trace(M, params.perception).nodes_px)
    return {"frames": len(fr), "times": res, "nodes": (nodes_v / len(fr), nodes_s / len(fr))}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="4 scenes, 3 repeats, no accuracy table")
    ap.add_argument("--repeats", type=int, default=None)
    args = ap.parse_args()
    params = load_params()
    n_scenes = 4 if args.quick else len(ROPES) * len(SHAPES)
    repeats = args.repeats or (3 if args.quick else 7)
    segs = {r: reference_segmenter(r, params) for r in ROPES}
    print(f"perception benchmark: 1 thread, {n_scenes} scenes x 2 cameras, {repeats} repeats per frame, "
          f"load average {os.getloadavg()[0]:.2f}")
    print(f"{'resolution':<11} {'step':<24} {'CPU median ms':>14} {'CPU p99 ms':>11} {'CPU min ms':>11} "
          f"{'wall median ms':>15} {'wall p99 ms':>12}")
    for width, height in ((640, 360), (1280, 720)):
        r = bench_resolution(width, height, params, segs, n_scenes, repeats)
        med = {}
        for step, ts in r["times"].items():
            wall, cpu = np.array(ts).T
            med[step] = float(np.median(cpu))
            print(f"{width}x{height:<7} {step:<24} {med[step]:>14.2f} {np.percentile(cpu, 99):>11.2f} "
                  f"{cpu.min():>11.2f} {np.median(wall):>15.2f} {np.percentile(wall, 99):>12.2f}")
        print(f"{width}x{height:<7} ratio per-camera full / w/o new steps (CPU medians): "
              f"{med['per-camera full'] / med['per-camera w/o new']:.3f}x")
        print(f"{width}x{height:<7} ratio per-camera instance / full (CPU medians): "
              f"{med['per-camera instance'] / med['per-camera full']:.3f}x")
        ratio = med["trace (skeletonize)"] / med["trace (voronoi)"]
        print(f"{width}x{height:<7} ratio skeletonize / voronoi trace (CPU medians): {ratio:.2f}x "
              f"(mean nodes per frame: voronoi {r['nodes'][0]:.0f}, skeleton {r['nodes'][1]:.0f})")
    print("targets at 640x360: per-camera full <= 10 ms (issue 15), trace (voronoi) <= 2.5 ms")
    if args.quick:
        return 0
    print("\naccuracy (seed 0, 640x360; P/R = 2D precision/recall at 3 px, cov = centreline within 1 cm)")
    for shape in SHAPES:
        rows = [evaluate_scene(r, shape, 0, params, segmenter=segs[r]) for r in ROPES]
        for row in rows:
            print(f"  {row.rope:6s} {shape:8s} {row.summary()}")
        p = np.mean([v for row in rows for v in row.precision.values()])
        rec = np.mean([v for row in rows for v in row.recall.values()])
        err = np.mean([row.fused_error_m for row in rows])
        print(f"  mean {shape:8s}: P={p:.3f} R={rec:.3f} fused error {1e3 * err:.2f} mm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
