"""Perception: RGB-D frame -> rope mask -> Voronoi trace -> 3D points -> fused RopeState.

Per camera (:class:`~assistdlo.perception.pipeline.CameraPipeline`)::

    I ─┬─ B(I): HSV saturation + Otsu ──────────┐            (mask.hsv_otsu_mask)
       └─ S(I): Segmenter (colour model | sam2) ┴─ M = S AND B, clean-up   (segment, mask)
    M ── contour samples ── Voronoi ── inside-M graph ── max-geodesic endpoints
      ── prune terminal branches (loops survive) ── trace nodes (u, v)     (trace)
    nodes + depth D ── window median ── pinhole back-projection (+ radius along the ray)
      ── T_world_camera ── points in the task frame                        (project)

Both cameras (:class:`~assistdlo.perception.pipeline.RopeEstimator`)::

    left, right clouds ── drop clouds older than 1 s ── union
      ── open3d voxel grid: coarse (control) and fine (display) ── RopeState   (fusion)

Modules: ``segment`` (Segmenter registry, colour model), ``sam2_backend``
(optional), ``mask``, ``trace``, ``skeleton`` (the scikit-image baseline),
``project``, ``fusion``, ``pipeline``, ``single`` (one image, used by
``assistdlo perceive``) and ``evaluate`` (accuracy against synthetic ground
truth; imports :mod:`assistdlo.sim` lazily).
"""
