"""Perception: RGB-D frame -> rope mask -> Voronoi trace -> 3D points -> fused RopeState.

Per camera (:class:`~assistdlo.perception.pipeline.CameraPipeline`)::

    I ─┬─ B(I): HSV saturation + Otsu ──────────┐            (mask.hsv_otsu_mask)
       └─ S(I): Segmenter (colour model | sam2) ┴─ M = S AND B, clean-up   (segment, mask)
    M ── contour samples ── Voronoi ── inside-M graph ── max-geodesic endpoints
      ── prune terminal branches (loops survive) ── trace nodes (u, v)     (trace)
      ── strands through crossings (minimal bending), crossing list, over/under  (traverse)
    M ── area vs traced tube ── confidence (implausible masks are not fused)     (instance)
    nodes + depth D ── window median ── pinhole back-projection (+ radius along the ray)
      ── T_world_camera ── points in the task frame                        (project)

Both cameras (:class:`~assistdlo.perception.pipeline.RopeEstimator`)::

    left, right clouds ── drop clouds older than 1 s ── union
      ── open3d voxel grid: coarse (control) and fine (display) ── RopeState   (fusion)
      ── rope memory: out-of-view voxels, aged, for the barrier only           (memory)

One image with prompts (``assistdlo perceive``, real photos): every cable-like
pixel ── strands through crossings ── the strands the prompts are on, confirmed
by the prompted colour model ── instance mask (``instance``, ``single``).

Modules: ``segment`` (Segmenter registry, colour model), ``sam2_backend``
(optional), ``mask``, ``trace``, ``traverse``, ``instance``, ``skeleton`` (the
scikit-image baseline), ``project``, ``fusion``, ``memory``, ``pipeline``,
``single`` (one image, used by ``assistdlo perceive``) and ``evaluate_real``
(accuracy on labelled real photos); accuracy against synthetic ground truth needs
the simulator and lives in :mod:`assistdlo.sim.evaluate`. ``params`` holds the
section :class:`~assistdlo.perception.params.PerceptionParams`: every component
takes it (or its scalars), never the whole aggregate. Design notes: ``docs/perception.md``.
"""
