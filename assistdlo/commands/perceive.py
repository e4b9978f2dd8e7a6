"""``assistdlo perceive IMAGE``: rope mask, ordered strands, crossings and 3D points of one image.

Works on any RGB photo (JPEG/PNG, any size). Without ``--prompt`` the mask is
every cable-like pixel and the JSON lists every strand and crossing of the
scene; with prompts on one cable, only that cable (its strands through the
crossings, its crossings with itself and the others). ``--depth`` (uint16
PNG, millimetres) with ``--intrinsics fx,fy,cx,cy`` adds 3D points in the
camera frame and which strand is over at each crossing. An implausible mask
(too large, not tube-shaped, prompts outside) is flagged in the JSON
(``implausible``, ``confidence``) and printed as a warning.

Inputs must be regular readable files (a FIFO would block); intrinsics and
the depth scale are checked against ``perception.focal_px_min/max`` and
``perception.depth_scale_max_m``. Outputs are written all-or-nothing: a full
disk or a permission error is one error and leaves no partial file.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import stat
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
    p.add_argument("--overlay", metavar="PNG", help="write an overlay picture here (.png or .jpg)")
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


_OVERLAY_SUFFIXES = (".png", ".jpg", ".jpeg")


def _check_file(path: str, what: str) -> None:
    """A regular, readable file, else an InputError (a FIFO or device would block or mislead)."""
    try:
        st = os.stat(path)
    except FileNotFoundError as err:
        raise InputError(f"{what} {path!r} does not exist") from err
    except OSError as err:
        raise InputError(f"{what} {path!r} cannot be read: {err.strerror or err}") from err
    if not stat.S_ISREG(st.st_mode):
        kind = "a FIFO" if stat.S_ISFIFO(st.st_mode) else "a folder" if stat.S_ISDIR(st.st_mode) else \
            "not a regular file"
        raise InputError(f"{what} {path!r} is {kind}; give an image file (PNG or JPEG)")
    if not os.access(path, os.R_OK):
        raise InputError(f"{what} {path!r} cannot be read: permission denied")


def _read(path: str, flags: int, what: str) -> np.ndarray:
    _check_file(path, what)
    img = cv2.imread(path, flags)
    if img is None:
        raise InputError(f"{what} {path!r} cannot be read as an image (not PNG/JPEG, or damaged)")
    return img


def _check_intrinsics(vals: list[float], size_wh: tuple[int, int], pp) -> None:
    """Physical ranges: focal lengths within the parameters' bounds, principal point on the image."""
    fx, fy, cx, cy = vals
    lo, hi = pp.focal_px_min, pp.focal_px_max
    for name, f in (("fx", fx), ("fy", fy)):
        if not lo <= f <= hi:
            raise InputError(f"--intrinsics {name} must be in [{lo:g}, {hi:g}] px "
                             f"(perception.focal_px_min/max), got {f:g}")
    w, h = size_wh
    if not (0.0 <= cx <= w and 0.0 <= cy <= h):
        raise InputError(f"--intrinsics principal point (cx, cy) must lie on the {w}x{h} image "
                         f"(0..{w}, 0..{h}), got ({cx:g}, {cy:g})")


def run(args: argparse.Namespace) -> int:
    from assistdlo.perception.single import draw_overlay, perceive_image

    params = load_params(args.params)
    pp = params.perception
    check_positive(args.depth_scale, "--depth-scale", "metres per depth unit")
    if args.depth_scale > pp.depth_scale_max_m:
        raise InputError(f"--depth-scale must be <= {pp.depth_scale_max_m:g} m per unit "
                         f"(perception.depth_scale_max_m), got {args.depth_scale:g}")
    if args.overlay and Path(args.overlay).suffix.lower() not in _OVERLAY_SUFFIXES:
        raise InputError(f"--overlay {args.overlay!r} must end in .png, .jpg or .jpeg (an image), "
                         f"got suffix {Path(args.overlay).suffix or '(none)'!r}")
    rgb = cv2.cvtColor(_read(args.image, cv2.IMREAD_COLOR, "image"), cv2.COLOR_BGR2RGB)
    mask = None
    if args.mask:
        mask = _read(args.mask, cv2.IMREAD_GRAYSCALE, "--mask") > 0
    depth_m = K = None
    if args.depth:
        if not args.intrinsics:
            raise InputError("--depth needs --intrinsics fx,fy,cx,cy")
        vals = _floats(args.intrinsics, 4, "--intrinsics")
        _check_intrinsics(vals, (rgb.shape[1], rgb.shape[0]), pp)
        raw = _read(args.depth, cv2.IMREAD_UNCHANGED, "--depth")
        if raw.ndim != 2 or raw.dtype != np.uint16:
            raise InputError(f"--depth must be a single-channel uint16 PNG, got {raw.dtype} shape {raw.shape}")
        depth_m = raw.astype(np.float32) * np.float32(args.depth_scale)
        depth_m[raw == 0] = np.nan
        fx, fy, cx, cy = vals
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    prompts = np.array([_floats(p, 2, "--prompt") for p in args.prompt]) if args.prompt else None
    res = perceive_image(rgb, params.perception, mask=mask, prompts_xy=prompts, depth_m=depth_m, K=K)
    doc = {"image": str(args.image), **res.to_json()}
    over = None
    if args.overlay:
        over = cv2.cvtColor(draw_overlay(rgb, res.mask, res.trace, res.crossings), cv2.COLOR_RGB2BGR)
    _write_outputs(args.json, json.dumps(doc) + "\n", args.overlay, over)
    crossings = ("crossings not counted (implausible mask)" if res.n_crossings is None
                 else f"{len(res.crossings)} crossing(s)")
    print(f"{res.mask_source}: {len(res.trace.nodes_px)} nodes, {len(res.trace.paths)} path(s), "
          f"{res.trace.path_length_px():.0f} px, {crossings} -> {args.json}")
    for note in res.notes:
        print(f"{'warning' if note.startswith('implausible') else 'note'}: {note}")
    if args.overlay:
        print(f"overlay -> {args.overlay}")
    return 0


def _write_outputs(json_path: str, text: str, overlay_path: str | None, overlay_bgr: np.ndarray | None) -> None:
    """Write the JSON and the overlay all-or-nothing: both to temporary siblings, then both renamed.

    A failure to write either (full disk, permission, read-only file system)
    is one InputError naming the file and leaves neither.
    """
    if overlay_path is not None and Path(overlay_path).resolve() == Path(json_path).resolve():
        raise InputError(f"--overlay {overlay_path!r} is the same file as --json")
    data = None
    if overlay_path is not None:
        ok, buf = cv2.imencode(Path(overlay_path).suffix.lower(), overlay_bgr)
        if not ok:
            raise InputError(f"--overlay {overlay_path!r} cannot be encoded")
        data = buf.tobytes()
    current = json_path
    written: list[Path] = []
    try:
        with contextlib.ExitStack() as stack:
            tmp_json = stack.enter_context(atomic_path(json_path))
            tmp_over = None if overlay_path is None else stack.enter_context(atomic_path(overlay_path))
            tmp_json.write_text(text, encoding="utf-8")
            if tmp_over is not None:
                current = overlay_path
                tmp_over.write_bytes(data)
            written = [Path(json_path)] + ([Path(overlay_path)] if overlay_path else [])
    except OSError as err:
        for path in written:  # a rename failed after the other one succeeded: take it back
            path.unlink(missing_ok=True)
        raise InputError(f"cannot write {current!r}: {err.strerror or err} [errno {err.errno}]; "
                         "no output was written") from err


def demo(out: Path, params: Params) -> list[str]:
    """Perceive synthetic two-camera scenes; write overlays, a top view vs ground truth and the
    trace stages of a knotted scene under ``out/figures``; return accuracy lines."""
    from assistdlo.sim.evaluate import (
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
            plot_trace_stages(res.left_rgb, left.mask, params.perception, stages)
            lines.append(f"  trace stages -> {stages}")
    return lines
