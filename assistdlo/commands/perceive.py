"""``assistdlo perceive IMAGE``: rope mask, Voronoi trace and 3D points of one image.

Works on any RGB photo (JPEG/PNG, any size). Without ``--prompt`` the mask is
``B(I)`` (HSV saturation + Otsu) alone; with prompts on the rope the colour
segmenter is initialised from them and ``M = S AND B``. ``--depth`` (uint16
PNG, millimetres) with ``--intrinsics fx,fy,cx,cy`` adds 3D points in the
camera frame.
"""

from __future__ import annotations

import argparse
import contextlib
import json
from pathlib import Path

import cv2
import numpy as np

from assistdlo.commands.common import check_positive
from assistdlo.errors import InputError
from assistdlo.files import atomic_path
from assistdlo.params import Params, load_params

__all__ = ["demo", "register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("perceive", help="rope mask, trace and 3D points of one image")
    p.add_argument("image", help="RGB image (PNG or JPEG, any size)")
    p.add_argument("--mask", help="use this mask (nonzero = rope) instead of segmenting")
    p.add_argument("--depth", help="aligned depth PNG, uint16 millimetres (0 = invalid)")
    p.add_argument("--depth-scale", type=float, default=0.001, help="metres per depth unit (default 0.001)")
    p.add_argument("--intrinsics", help="fx,fy,cx,cy in pixels (needed with --depth)")
    p.add_argument("--prompt", action="append", default=[], metavar="U,V",
                   help="a positive point prompt on the rope (repeatable)")
    p.add_argument("--json", required=True, metavar="OUT", help="output JSON file")
    p.add_argument("--overlay", metavar="PNG", help="write an overlay picture here")
    p.add_argument("--params", metavar="FILE", help="TOML file of parameter overrides")
    p.set_defaults(func=run)


def _floats(text: str, n: int, what: str) -> list[float]:
    try:
        vals = [float(x) for x in text.split(",")]
    except ValueError as err:
        raise InputError(f"{what} must be {n} comma-separated numbers, got {text!r}") from err
    if len(vals) != n or not all(np.isfinite(vals)):
        raise InputError(f"{what} must be {n} finite comma-separated numbers, got {text!r}")
    return vals


def _read(path: str, flags: int, what: str) -> np.ndarray:
    img = cv2.imread(path, flags)
    if img is None:
        raise InputError(f"{what} {path!r} cannot be read as an image (missing or not PNG/JPEG)")
    return img


def run(args: argparse.Namespace) -> int:
    from assistdlo.perception.single import draw_overlay, perceive_image

    params = load_params(args.params)
    check_positive(args.depth_scale, "--depth-scale", "metres per depth unit")
    rgb = cv2.cvtColor(_read(args.image, cv2.IMREAD_COLOR, "image"), cv2.COLOR_BGR2RGB)
    mask = None
    if args.mask:
        mask = _read(args.mask, cv2.IMREAD_GRAYSCALE, "--mask") > 0
    depth_m = K = None
    if args.depth:
        if not args.intrinsics:
            raise InputError("--depth needs --intrinsics fx,fy,cx,cy")
        raw = _read(args.depth, cv2.IMREAD_UNCHANGED, "--depth")
        if raw.ndim != 2 or raw.dtype != np.uint16:
            raise InputError(f"--depth must be a single-channel uint16 PNG, got {raw.dtype} shape {raw.shape}")
        depth_m = raw.astype(np.float32) * np.float32(args.depth_scale)
        depth_m[raw == 0] = np.nan
        fx, fy, cx, cy = _floats(args.intrinsics, 4, "--intrinsics")
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    prompts = np.array([_floats(p, 2, "--prompt") for p in args.prompt]) if args.prompt else None
    res = perceive_image(rgb, params, mask=mask, prompts_xy=prompts, depth_m=depth_m, K=K)
    doc = {"image": str(args.image), **res.to_json()}
    over = None
    if args.overlay:
        over = cv2.cvtColor(draw_overlay(rgb, res.mask, res.trace), cv2.COLOR_RGB2BGR)
    _write_outputs(args.json, json.dumps(doc) + "\n", args.overlay, over)
    print(f"{res.mask_source}: {len(res.trace.nodes_px)} nodes, {len(res.trace.paths)} path(s), "
          f"{res.trace.path_length_px():.0f} px -> {args.json}")
    for note in res.notes:
        print(f"note: {note}")
    if args.overlay:
        print(f"overlay -> {args.overlay}")
    return 0


def _write_outputs(json_path: str, text: str, overlay_path: str | None, overlay_bgr: np.ndarray | None) -> None:
    """Write the JSON and the overlay all-or-nothing: both to temporary siblings, then both renamed.

    A failure to write either leaves neither (nor their previous versions' replacement).
    """
    if overlay_path is not None and Path(overlay_path).resolve() == Path(json_path).resolve():
        raise InputError(f"--overlay {overlay_path!r} is the same file as --json")
    with contextlib.ExitStack() as stack:
        tmp_json = stack.enter_context(atomic_path(json_path))
        tmp_over = None if overlay_path is None else stack.enter_context(atomic_path(overlay_path, suffix=".png"))
        tmp_json.write_text(text, encoding="utf-8")
        if tmp_over is not None:
            try:
                ok = cv2.imwrite(str(tmp_over), overlay_bgr)
            except cv2.error as err:
                raise InputError(f"--overlay {overlay_path!r} cannot be written: {err}") from err
            if not ok:
                raise InputError(f"--overlay {overlay_path!r} cannot be written")


def demo(out: Path, params: Params) -> list[str]:
    """Perceive synthetic two-camera scenes; write overlays, a top view vs ground truth and the
    trace stages of a knotted scene under ``out/figures``; return accuracy lines."""
    from assistdlo.perception.evaluate import (
        evaluate_scene,
        plot_top_view,
        plot_trace_stages,
        reference_segmenter,
    )

    out = Path(out)
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    seg = reference_segmenter("Blue", params)
    lines = []
    for shape in ("s_curve", "knot"):
        res = evaluate_scene("Blue", shape, seed=0, params=params, segmenter=seg)
        overlay = fig_dir / f"perception_overlay_{shape}.png"
        with atomic_path(overlay, suffix=".png") as tmp:
            cv2.imwrite(str(tmp), cv2.cvtColor(res.overlay_rgb, cv2.COLOR_RGB2BGR))
        top = fig_dir / f"perception_top_view_{shape}.png"
        plot_top_view(res, top)
        lines += [f"Blue {shape} seed 0: {res.summary()}", f"  -> {overlay}, {top}"]
        if shape == "knot":
            stages = fig_dir / "perception_trace_stages.png"
            left = res.observations["left"]
            plot_trace_stages(res.left_rgb, left.mask, params, stages)
            lines.append(f"  trace stages -> {stages}")
    return lines
