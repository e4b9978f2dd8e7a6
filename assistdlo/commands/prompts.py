"""``assistdlo prompts``: colour-segmenter prompts for a user's own bag.

Examples::

    assistdlo prompts trial.bag --camera left --at 1.5 --out trial.prompts.json
    assistdlo prompts trial.bag --camera left --at 1.5 --point 210,95 --point 230,101 \\
        --out trial.prompts.json
    assistdlo prompts trial.bag --camera right --at 1.5 --point 180,80 --out trial.prompts.json

Picks the colour frame of ``--camera`` nearest ``--at`` seconds after the log's
first message, writes it as ``<name>.prompt_<camera>.png`` beside the prompts
file, the prompts (one entry per camera; an existing file keeps its other
cameras' entries) and ``<name>.prompt_<camera>.overlay.png``: the points and
the rope mask the colour model built from them finds in that frame. Without
``--point`` only the frame is written, to pick the pixels in an image viewer.

The prompts file (``assistdlo replay`` reads ``<log stem>.prompts.json`` beside
a log by default) is a JSON list, one object per reference image::

    [{"camera": "left", "image": "trial.prompt_left.png", "points": [[210.0, 95.0]]}]

``image`` is relative to the file, ``points`` are pixels ``[u, v]`` (column,
row) on the rope, ``labels`` (1 rope, 0 background, per point) is optional.

The mask the points give is checked as perception checks every mask
(:func:`assistdlo.perception.instance.mask_confidence`): a mask covering more
than ``perception.implausible_area_frac`` of the frame, far larger than its
traced tube, or missing some of the points is written with a loud warning
(stderr); when *no* point lies on the mask (points on the background, whose
colour model finds no rope under them) nothing is written and the exit status
is 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from assistdlo.errors import InputError, format_choices
from assistdlo.perception.params import PerceptionParams


def _point(text: str) -> tuple[float, float]:
    u, sep, v = text.partition(",")
    try:
        pt = (float(u), float(v))
    except ValueError:
        pt = (math.nan, math.nan)
    if not sep or not all(math.isfinite(c) for c in pt):
        raise argparse.ArgumentTypeError(f"--point must be U,V in pixels (e.g. 210,95), got {text!r}")
    return pt


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("prompts", help="colour-segmenter prompts for your own bag (reference frame, "
                       "points, overlay)", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", metavar="BAG", help="ROS 1 bag, ROS 2 bag folder or MCAP")
    p.add_argument("--camera", default="left", help="camera of the topic map (default left)")
    p.add_argument("--at", type=float, default=0.0, metavar="S",
                   help="seconds after the log's first message (default 0: the first frame)")
    p.add_argument("--point", type=_point, action="append", default=[], metavar="U,V",
                   help="a pixel on the rope (repeatable)")
    p.add_argument("--out", required=True, metavar="JSON", help="prompts file to write or update")
    p.add_argument("--topics", metavar="FILE", help="TOML topic map (default: data/topics.toml)")
    p.add_argument("--params", metavar="FILE", help="TOML file of parameter overrides")
    p.set_defaults(func=run)


def pick_frame(log: str | Path, camera: str, at_s: float, topic_map=None) -> tuple[float, np.ndarray]:
    """The colour frame of ``camera`` nearest ``at_s`` after the log's start: ``(t_s, rgb (H, W, 3))``.

    Raises
    ------
    InputError
        Unknown camera, no colour topic, ``at_s`` outside the log.
    """
    from assistdlo.io import decode as D
    from assistdlo.io.readers import open_log
    from assistdlo.io.topics import default_topic_map

    tm = topic_map or default_topic_map()
    if camera not in tm.cameras:
        raise InputError(f"--camera must be {format_choices(sorted(tm.cameras))}, got {camera!r}")
    with open_log(log) as r:
        topics = r.topics()
        color = tm.cameras[camera].color
        if color not in topics and f"{color}/compressed" in topics:
            color = f"{color}/compressed"
        if color not in topics:
            raise InputError(f"{log}: no colour topic {color!r} for camera {camera!r}; the log has "
                             f"{format_choices(sorted(topics))}")
        t0 = next(iter(r.messages()), None)
        if t0 is None:
            raise InputError(f"{log}: the log has no messages")
        start = t0.log_time
        best = None
        for m in r.messages([color]):
            d = abs(m.log_time - start - at_s)
            if best is None or d < best[0]:
                best = (d, m)
            elif m.log_time - start > at_s:
                break
        if best is None:
            raise InputError(f"{log}: topic {color!r} has no messages")
        m = best[1]
        if at_s - (m.log_time - start) > 1.0:
            raise InputError(f"--at {at_s} s is past the last frame of {color!r} "
                             f"({m.log_time - start:.3f} s into the log)")
        rgb = D.decode_color(m.msg, m.msgtype, f"{log}: topic {color!r}")
    return m.log_time - start, rgb


def _overlay(rgb: np.ndarray, mask: np.ndarray | None, points: np.ndarray) -> np.ndarray:
    """BGR overlay: the mask tinted, each prompt point a ring."""
    import cv2

    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    if mask is not None:
        tint = bgr.copy()
        tint[mask] = (0, 255, 255)
        bgr = cv2.addWeighted(bgr, 0.5, tint, 0.5, 0.0)
    r = max(3, round(min(rgb.shape[:2]) / 60))
    for u, v in points:
        cv2.circle(bgr, (round(u), round(v)), r, (255, 0, 255), 2)
    return bgr


def check_mask(mask: np.ndarray, pts: np.ndarray, pp: PerceptionParams) -> list[str]:
    """Why the prompts' mask is implausible (``[]`` when it is not): the perception check.

    Raises
    ------
    InputError
        No prompt lies on the mask (the prompts are not on a rope).
    """
    from assistdlo.perception.instance import mask_confidence
    from assistdlo.perception.trace import extract_trace
    from assistdlo.perception.traverse import traverse

    trace = extract_trace(mask, pp)
    tv = traverse(trace, pp)
    length = (sum(tv.length_px(i) for i in range(len(tv.paths))) if tv.paths
              else trace.path_length_px())
    conf = mask_confidence(mask, length, tv.width_px or 1.0, pp, pts)
    if conf.mask_px == 0 or conf.prompts_covered == 0.0:
        raise InputError(f"none of the {len(pts)} --point pixels lies on the rope mask their colour "
                         f"model gives ({conf.mask_px} pixels; " + "; ".join(conf.reasons)
                         + "): put the points on the rope (look at the frame image first)")
    return list(conf.reasons)


def run(args: argparse.Namespace) -> int:
    import cv2

    from assistdlo.files import atomic_write_files
    from assistdlo.io.readers import detect_format
    from assistdlo.io.topics import load_topic_map
    from assistdlo.params import load_params

    if not (math.isfinite(args.at) and args.at >= 0):
        raise InputError(f"--at must be a finite number of seconds >= 0, got {args.at!r}")
    params = load_params(args.params)
    detect_format(args.log)
    t, rgb = pick_frame(args.log, args.camera, args.at, load_topic_map(args.topics))
    h, w = rgb.shape[:2]
    pts = np.asarray(args.point, dtype=float).reshape(-1, 2)
    bad = [f"{u:g},{v:g}" for u, v in pts if not (0 <= u <= w - 1 and 0 <= v <= h - 1)]
    if bad:
        raise InputError(f"--point {', '.join(bad)} outside the {w}x{h} frame (u in 0..{w - 1}, "
                         f"v in 0..{h - 1})")
    out = Path(args.out)
    base = out.name.removesuffix(".json").removesuffix(".prompts")
    image = f"{base}.prompt_{args.camera}.png"
    entries = _existing(out, args.camera)
    files = [(out.parent / image, cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))[1].tobytes())]
    mask = None
    if len(pts):
        from assistdlo.perception.segment import ColourModelSegmenter

        mask = ColourModelSegmenter.from_rgb(rgb, pts, params=params.perception).segment(rgb)
        implausible = check_mask(mask, pts, params.perception)
        entries.append({"camera": args.camera, "image": image, "points": np.round(pts, 2).tolist()})
        entries.sort(key=lambda e: str(e.get("camera")))
        files.append((out, (json.dumps(entries, indent=1) + "\n").encode()))
    overlay = out.parent / f"{base}.prompt_{args.camera}.overlay.png"
    files.append((overlay, cv2.imencode(".png", _overlay(rgb, mask, pts))[1].tobytes()))
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_files(files)
    print(f"{args.log}: camera {args.camera} frame at {t:.3f} s ({w}x{h}) -> {out.parent / image}")
    if mask is None:
        print(f"  no --point given: pick pixels on the rope in {out.parent / image}, then run again "
              "with --point U,V ...")
    else:
        print(f"  {len(pts)} points; the colour model finds {int(mask.sum())} rope pixels "
              f"({100 * mask.mean():.1f} % of the frame) -> {out}")
        if implausible:
            print(f"assistdlo prompts: WARNING: implausible rope mask ({'; '.join(implausible)}): "
                  f"these prompts will not find the rope; check {overlay} and put the points on "
                  "the rope", file=sys.stderr)
            print(f"  WARNING: implausible rope mask ({'; '.join(implausible)})")
    print(f"  overlay: {overlay}")
    return 0


def _existing(out: Path, camera: str) -> list[dict]:
    """The other cameras' entries of an existing prompts file."""
    if not out.exists():
        return []
    try:
        doc = json.loads(out.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as err:
        raise InputError(f"--out {str(out)!r} exists but is not a prompts JSON file: {err}") from err
    if not isinstance(doc, list):
        doc = [doc]
    return [e for e in doc if isinstance(e, dict) and e.get("camera") != camera]
