"""``assistdlo recover``: a complete MCAP from a killed recording (``.partial`` or no summary).

Reads the file linearly up to its last complete chunk (``mcap``'s
StreamReader; chunk CRCs checked unless ``--no-verify``) and writes every
complete message, unchanged, into a new MCAP with chunk indexes, statistics
and a summary. The prompts file of ``S.mcap.partial`` is ``S.prompts.json``
already, so the recovered ``S.mcap`` replays with them.

Examples::

    assistdlo recover sessions/sim-20261217T231500Z.mcap.partial     # -> ...Z.mcap
    assistdlo recover S.mcap.partial --out S.mcap
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from assistdlo.errors import InputError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("recover", help="write a complete MCAP from a killed recording (.partial)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", metavar="FILE", help="MCAP without a summary, e.g. S.mcap.partial")
    p.add_argument("--out", metavar="OUT",
                   help="complete MCAP to write (default: FILE without .partial)")
    p.add_argument("--force", action="store_true", help="replace OUT if it exists")
    p.add_argument("--no-verify", action="store_true",
                   help="do not check chunk CRCs (copies corrupt chunks as they are)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from assistdlo.io.mcap_stream import recover
    from assistdlo.io.readers import detect_format
    from assistdlo.online.record import PARTIAL_SUFFIX, final_path

    src = Path(args.file)
    if detect_format(src) != "mcap":  # missing, FIFO, unreadable, not an MCAP: one clear error
        raise InputError(f"{src}: recover reads MCAP files; this is a {detect_format(src)} log")
    if args.out is None:
        if not src.name.endswith(PARTIAL_SUFFIX):
            raise InputError(f"--out is needed: {str(src)!r} does not end in {PARTIAL_SUFFIX!r}")
        out = final_path(src)
    else:
        out = Path(args.out)
    if out.suffix.lower() != ".mcap":
        raise InputError(f"--out must end in '.mcap', got {str(out)!r}")
    if out.exists() and not args.force:
        raise InputError(f"--out {str(out)!r} exists; choose another path or pass --force")
    found = recover(src, out, verify=not args.no_verify)
    result = {"file": str(src), "out": str(out), "messages": found.n_messages,
              "duration_s": round(found.duration_s, 6), "complete": found.end is None,
              "stopped": found.end}
    if args.json:
        print(json.dumps(result, indent=1))
        return 0
    state = "complete file" if found.end is None else f"stopped at: {found.end}"
    print(f"recovered {found.n_messages} messages spanning {found.duration_s:.3f} s ({state}) -> {out}")
    return 0
