"""``assistdlo study simulate``: every trial of a design, one MCAP log each, a manifest, resumable.

* ``out/<trial>.mcap`` (+ ``<trial>.prompts.json``): an ordinary online session
  log (``/trial/meta``, ``/trial/events``, frames, inputs, commands);
* ``out/manifest.csv``: one row per trial (the columns ``assistdlo replay
  --manifest`` reads: ``log, participant, expertise, rope, mode, trial, order``,
  then the simulator's own columns: ``perception``, seeds, ``crossings_start/end``,
  ``success_sim``, ``tct_sim_s``, disturbance, ``dropped`` (the rope fell off the
  table: a failure), ``sim_s``, ``wall_s`` and ``cpu_s`` (the worker's CPU time for
  the trial: on a shared machine wall time says little), ``status``, ``error``,
  ``spec_digest``), rewritten atomically after every trial;
* ``out/design.toml``: the design file the runs came from.

A trial is complete when its log exists and its manifest row has status ``ok``
and the same ``spec_digest`` (the trial's full specification); anything else is
(re)run. Trials run in this process (``workers=1``), on a process pool, or on an
existing ``dask.distributed`` scheduler; each trial is deterministic, so the logs
are the same whichever is used. A failing trial is recorded (``status=failed``
with its one-line error) and never stops the others.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from assistdlo.errors import InputError
from assistdlo.files import atomic_write_text
from assistdlo.study.design import StudyDesign, trial_specs

__all__ = ["MANIFEST_COLUMNS", "read_manifest", "simulate"]

MANIFEST_COLUMNS = ("log", "participant", "expertise", "rope", "mode", "trial", "order", "repeat",
                    "perception", "layout_seed", "operator_seed", "crossings", "crossings_start",
                    "crossings_end", "success_sim", "tct_sim_s", "safety_stops_sim", "moves", "grasps",
                    "disturbance_max_m", "disturbance_mean_m", "dropped", "sim_s", "wall_s", "cpu_s", "status", "error",
                    "spec_digest")


def _digest(spec: dict) -> str:
    return hashlib.sha256(json.dumps(spec, sort_keys=True, default=str).encode()).hexdigest()[:16]


def read_manifest(path: str | Path) -> list[dict[str, str]]:
    """The rows of a study manifest (empty when there is none yet)."""
    p = Path(path)
    if not p.is_file():
        return []
    with open(p, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _write_manifest(path: Path, rows: dict[str, dict], order: list[str]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=MANIFEST_COLUMNS, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for name in order:
        if name in rows:
            w.writerow(rows[name])
    atomic_write_text(path, buf.getvalue())


def _job(spec: dict, out_dir: str) -> dict[str, Any]:
    """Run one trial; never raises (a failure is a row)."""
    from assistdlo.study.trial import run_trial

    base = {k: spec[k] for k in ("participant", "expertise", "rope", "mode", "trial", "order", "repeat",
                                 "perception", "layout_seed", "operator_seed", "crossings")}
    base.update(log=f"{spec['name']}.mcap", spec_digest=_digest(spec))
    for stale in (Path(out_dir) / f"{spec['name']}.mcap", Path(out_dir) / f"{spec['name']}.mcap.partial"):
        if stale.exists():
            stale.unlink()
    try:
        res = run_trial(spec, out_dir)
    except Exception as err:  # one failing trial never stops the batch
        msg = f"{type(err).__name__}: {err}".splitlines()[0][:300]
        return {**base, "status": "failed", "error": msg}
    return {**base, **res.row(), "status": "ok", "error": ""}


def _pool_init(parent: int) -> None:
    import cv2

    from assistdlo.io.procs import die_with_parent

    os.environ.setdefault("MUJOCO_GL", "osmesa")
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
    # one worker per core: OpenCV's own threads only contend with the other workers (the mask
    # step costs ~1.5x the CPU with two threads on two busy cores; same bytes either way)
    cv2.setNumThreads(1)
    die_with_parent(parent)


def simulate(design: StudyDesign, out_dir: str | Path, *, workers: int = 1, dask: str | None = None,
             resume: bool = True, progress: Callable[[dict], None] | None = None) -> dict[str, Any]:
    """Simulate every trial of ``design`` into ``out_dir``; returns counts and the manifest path.

    Parameters
    ----------
    design : StudyDesign
    out_dir : path
    workers : int
        Processes (1: this process).
    dask : str, optional
        Address of a running ``dask.distributed`` scheduler (wins over ``workers``).
    resume : bool
        Skip trials that are complete (see the module docs).
    progress : callable, optional
        Called with each finished trial's manifest row.
    """
    if not isinstance(workers, int) or workers < 1:
        raise InputError(f"--workers must be an integer >= 1, got {workers!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if design.path is not None:
        atomic_write_text(out / "design.toml", design.path.read_text(encoding="utf-8"))
    specs = trial_specs(design)
    names = [s["name"] for s in specs]
    manifest = out / "manifest.csv"
    rows = {r["trial"]: r for r in read_manifest(manifest) if r.get("trial") in set(names)}
    todo = []
    for s in specs:
        old = rows.get(s["name"])
        done = (resume and old is not None and old.get("status") == "ok"
                and old.get("spec_digest") == _digest(s) and (out / f"{s['name']}.mcap").is_file())
        if not done:
            todo.append(s)
    skipped = len(specs) - len(todo)
    # round robin over participants (each one's first trial, then each one's second, ...) so that
    # an interrupted run leaves a balanced part of the design
    todo.sort(key=lambda s: (s["order"], names.index(s["name"])))

    def collect(row: dict) -> None:
        rows[row["trial"]] = row
        _write_manifest(manifest, rows, names)
        if progress is not None:
            progress(row)

    if dask:
        _run_dask(dask, todo, str(out), collect)
    elif workers == 1 or len(todo) <= 1:
        for s in todo:
            collect(_job(s, str(out)))
    else:
        import multiprocessing as mp

        with ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=mp.get_context("spawn"),
                                 initializer=_pool_init, initargs=(os.getpid(),)) as ex:
            futures = [ex.submit(_job, s, str(out)) for s in todo]
            for f in as_completed(futures):
                collect(f.result())
    _write_manifest(manifest, rows, names)
    failed = sum(rows[n].get("status") != "ok" for n in names if n in rows)
    return {"trials": len(specs), "ran": len(todo), "skipped": skipped, "failed": failed,
            "manifest": str(manifest)}


def _run_dask(address: str, todo: list[dict], out: str, collect: Callable[[dict], None]) -> None:
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError as e:  # pragma: no cover - distributed is a dependency
        raise InputError("--dask needs dask.distributed: pip install distributed") from e
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError) as e:
        raise InputError(f"--dask {address!r}: no Dask scheduler answered ({e})") from e
    try:
        futures = [client.submit(_job, s, out, key=f"assistdlo-study-{s['name']}-{_digest(s)}", pure=False)
                   for s in todo]
        for f in dask_completed(futures):
            collect(f.result())
    finally:
        client.close()
