"""Batch replay: many trials on a process pool or a Dask cluster, resumable.

* :func:`find_trials` expands a folder (every ``.bag``, ``.mcap`` and ROS 2
  bag folder in it, recursively) or a glob pattern.
* :func:`replay_batch` replays the trials that are not already complete, with
  a ``rich`` progress bar, on ``workers`` processes (1: in this process)
  or on an existing ``dask.distributed`` scheduler. One failing trial never
  stops the others: its one-line error goes into ``index.csv``.
* Each replay is keyed by everything that changes its outputs
  (:func:`replay_key`): the log's content hash, the mode, the parameters, the
  topic map, the prompts (file and images), the trial metadata (manifest row)
  and outcome given, ``--images`` and the package version. A trial is up to
  date only when its summary holds the same key; ``resume=False`` always replays.
* Outputs are named ``<trial>.<mode>.*`` (:func:`~assistdlo.replay.run.output_name`),
  so replays under several modes live side by side in one folder.
* ``index.csv`` (one row per output in the folder, sorted, written atomically)
  holds the main summary fields and the key of every replay there, made now or before.
* A :class:`~assistdlo.io.trial.Manifest` gives each log its metadata; logs
  without a row and rows without a log are listed in the result.

Outputs are identical whatever the number of workers or the executor: each
trial is replayed by the same deterministic :func:`~assistdlo.replay.run.replay_trial`.
On an interrupt (SIGINT) pending trials are cancelled, running ones either
finish or remove their temporary files, and no index is written.
"""

from __future__ import annotations

import csv
import glob
import io
import itertools
import json
import os
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from assistdlo.errors import InputError
from assistdlo.files import atomic_write_text
from assistdlo.io.procs import folder_lock, is_temporary, remove_stale_temporaries, worker_init
from assistdlo.io.topics import TopicMap, default_topic_map
from assistdlo.io.trial import Manifest, ManifestRow
from assistdlo.params import Params
from assistdlo.replay.perception_cache import content_sha256, digest, prompts_sha256
from assistdlo.replay.run import (
    default_prompts,
    output_name,
    output_paths,
    parse_modes,
    replay_sweep,
    trial_name,
)

__all__ = [
    "INDEX_COLUMNS",
    "BatchResult",
    "batch_names",
    "find_trials",
    "is_complete",
    "replay_batch",
    "replay_job",
    "replay_key",
    "sweep_job",
]

INDEX_COLUMNS = (
    "output", "trial", "status", "error", "mode", "recorded_mode", "counterfactual", "participant",
    "rope", "condition", "duration_s", "messages_read", "frames_processed",
    "observations", "empty_observations", "time_engaged_left_s", "time_engaged_right_s",
    "min_barrier_h_m", "qp_corrections", "grasp_events", "outcome", "completion_time_s",
    "safety_stops", "warnings", "input_sha256", "params_sha256", "topics_sha256", "prompts_sha256",
    "meta_sha256", "images", "version", "key_sha256",
)


@dataclass
class BatchResult:
    """What a batch did: index rows, and which trials ran, were skipped or failed."""

    rows: list[dict[str, Any]] = field(default_factory=list)
    replayed: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)
    index: Path | None = None
    unmatched_logs: list[Path] = field(default_factory=list)  # logs the manifest does not name
    unused_rows: list[ManifestRow] = field(default_factory=list)  # manifest rows naming no log

    @property
    def ok(self) -> bool:
        return not self.failed


def _is_log(p: Path) -> bool:
    """A ROS 2 bag folder or a .bag/.mcap file, never a temporary or a ``.partial`` recording."""
    return ((p.is_dir() and (p / "metadata.yaml").exists()) or (
        p.is_file() and p.suffix in (".bag", ".mcap"))) and not is_temporary(p)


def batch_names(logs: Sequence[str | Path], roots: Sequence[str | Path] = ()) -> list[str]:
    """One unique trial name per log: :func:`~assistdlo.replay.run.trial_name` where that is unique,
    else the log's path relative to its root (the folder given), without suffix, joined by ``__``
    (``logs/a/t.bag`` and ``logs/b/t.bag`` under ``logs`` -> ``a__t``, ``b__t``).

    Raises
    ------
    InputError
        Names that are still not unique (logs outside every root).
    """
    logs = [Path(p) for p in logs]
    names = [trial_name(p) for p in logs]
    root_dirs = sorted((Path(r).resolve() for r in roots if Path(r).is_dir()), key=lambda r: -len(r.parts))
    out = []
    for p, n in zip(logs, names, strict=True):
        res = p.resolve()
        root = next((r for r in root_dirs if r in res.parents), None)
        if names.count(n) == 1 or root is None:
            out.append(n)
            continue
        rel = res.relative_to(root)
        out.append("__".join((*rel.parent.parts, trial_name(rel))))
    dup = sorted({n for n in out if out.count(n) > 1})
    if dup:
        raise InputError(f"trial names must be unique within a batch (outputs are "
                         f"<name>.<mode>.mcap); duplicates: {dup} (give their folder, so that "
                         "their paths below it name them)")
    return out


def find_trials(spec: str | Path | Sequence[str | Path], exclude: str | Path | None = None) -> list[Path]:
    """Logs named by a folder, a glob pattern, a path, or a list of these (sorted, unique).

    Files under ``exclude`` (the output folder) and files inside ROS 2 bag
    folders are left out.
    """
    specs = [spec] if isinstance(spec, (str, Path)) else list(spec)
    found: set[Path] = set()
    for s in specs:
        p = Path(s)
        if p.is_dir() and not _is_log(p):
            cands = [c for c in p.rglob("*") if _is_log(c)]
        elif p.exists():
            cands = [p]
        elif not glob.has_magic(str(s)):
            raise InputError(f"trial path {str(s)!r} does not exist (give a log, a folder of logs "
                             "or a glob pattern)")
        else:
            cands = [Path(c) for c in glob.glob(str(s), recursive=True) if _is_log(Path(c))]
        found.update(c.resolve() for c in cands)
    ex = Path(exclude).resolve() if exclude is not None else None
    bag_dirs = {c for c in found if c.is_dir()}
    out = sorted(c for c in found
                 if not (ex is not None and ex in c.parents)
                 and not any(d in c.parents for d in bag_dirs))
    if not out:
        raise InputError(f"no trials (.bag, .mcap or ROS 2 bag folders) found in {spec!s}")
    return out


_sha256_of = content_sha256
_digest = digest
_prompts_digest = prompts_sha256


def replay_key(log: str | Path, mode: str, params: Params, topic_map: TopicMap | None = None,
               prompts: str | Path | None = None, meta: dict[str, Any] | None = None,
               outcome: dict[str, Any] | None = None, images: bool = False,
               input_sha256: str | None = None) -> dict[str, Any]:
    """Everything that changes a replay's outputs, hashed (``key_sha256`` over the rest).

    ``input_sha256``: the log's :func:`~assistdlo.replay.perception_cache.content_sha256`, when known.
    """
    from assistdlo import __version__
    from assistdlo.replay.run import _params_digest

    log = Path(log)
    prompt = Path(prompts) if prompts is not None else default_prompts(log)
    key = {"input_sha256": input_sha256 or _sha256_of(log), "mode": mode, "params_sha256": _params_digest(params),
           "topics_sha256": _digest((topic_map or default_topic_map()).to_dict()),
           "prompts_sha256": _prompts_digest(prompt),
           "meta_sha256": _digest({"meta": meta or {}, "outcome": outcome or {}}) if meta or outcome else "",
           "images": bool(images), "version": __version__}
    key["key_sha256"] = _digest(key)
    return key


def is_complete(log: Path, out_dir: str | Path, key: dict[str, Any], name: str | None = None) -> bool:
    """True when the replay's outputs all exist and its summary holds the same ``key``.

    ``name``: the trial's name in its batch (:func:`batch_names`; default its :func:`trial_name`).
    """
    outs = output_paths(out_dir, _output(log, key["mode"], name))
    if not all(p.exists() for p in outs.all()):
        return False
    try:
        summary = json.loads(outs.summary.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError, UnicodeDecodeError):
        return False
    return isinstance(summary, dict) and (summary.get("replay_key") or {}).get("key_sha256") == \
        key["key_sha256"]


def _output(log: Path, mode: str, name: str | None) -> str:
    return output_name(log, mode) if name is None else f"{name}.{mode}"


def _one_line(err: BaseException, log: Path) -> str:
    text = " ".join(str(err).split()) or type(err).__name__
    if str(log) not in text and log.name not in text:
        text = f"{log}: {text}"
    return f"{type(err).__name__}: {text}"


def sweep_job(log: str | Path, out_dir: str | Path, modes: Sequence[str], params: Params,
              topic_map: TopicMap | None = None, prompts: str | Path | None = None,
              meta: dict[str, Any] | None = None, meta_source: str = "manifest",
              outcome: dict[str, Any] | None = None, images: bool = False,
              keys: Sequence[dict[str, Any] | None] | None = None, cache: str = "off",
              cache_folder: str | Path | None = None, perception_workers: int = 1,
              verify: bool = True, strict: bool = False, trial: str | None = None) -> list[dict[str, Any]]:
    """Replay one trial under ``modes`` in one pass (:func:`~assistdlo.replay.run.replay_sweep`).

    ``trial``: its name in the batch (:func:`batch_names`; default :func:`trial_name`).
    Never raises for a bad trial: every mode gets status 'failed' and the one-line error.
    """
    log = Path(log)
    modes = list(modes)
    keys = list(keys) if keys is not None else [None] * len(modes)
    trial = trial or trial_name(log)
    names = [f"{trial}.{m}" for m in modes]
    try:
        summaries = replay_sweep(log, out_dir, modes=modes, params=params, topic_map=topic_map,
                                 prompts=prompts, names=names, meta=meta, meta_source=meta_source,
                                 outcome=outcome, images=images, keys=keys, cache=cache,
                                 cache_folder=cache_folder, perception_workers=perception_workers,
                                 verify=verify, strict=strict, trial=trial)
    except Exception as err:  # the batch boundary: one bad trial must not stop the others
        return [{"output": n, "trial": trial, "status": "failed", "error": _one_line(err, log),
                 "key": k or {}, "mode": m} for n, k, m in zip(names, keys, modes, strict=True)]
    return [{"output": n, "trial": trial, "status": "ok", "error": "", "summary": s}
            for n, s in zip(names, summaries, strict=True)]


def replay_job(log: str | Path, out_dir: str | Path, mode: str, params: Params,
               topic_map: TopicMap | None = None, prompts: str | Path | None = None,
               meta: dict[str, Any] | None = None, meta_source: str = "manifest",
               outcome: dict[str, Any] | None = None, images: bool = False,
               key: dict[str, Any] | None = None, **kw: Any) -> dict[str, Any]:
    """Replay one trial under one mode; never raises for a bad trial (status 'failed' + one-line error)."""
    return sweep_job(log, out_dir, [mode], params, topic_map, prompts, meta, meta_source, outcome,
                     images, [key], **kw)[0]


def _row(result: dict[str, Any]) -> dict[str, Any]:
    row = dict.fromkeys(INDEX_COLUMNS, "")
    row.update(output=result["output"], trial=result["trial"], status=result["status"],
               error=result.get("error", ""), mode=result.get("mode", ""))
    row.update({k: v for k, v in (result.get("key") or {}).items() if k in INDEX_COLUMNS})
    s = result.get("summary")
    if s:
        engaged = s.get("time_engaged_s", {})
        meta = s.get("meta") or {}
        row.update(
            mode=s["mode"], recorded_mode=s.get("recorded_mode") or "",
            counterfactual="" if s.get("counterfactual") is None else s["counterfactual"],
            participant=meta.get("participant", ""), rope=meta.get("rope", ""),
            condition=meta.get("mode", ""), duration_s=s["duration_s"],
            messages_read=s["messages_read"],
            frames_processed=sum(s["frames_processed"].values()), observations=s["observations"],
            empty_observations=s["empty_observations"],
            time_engaged_left_s=engaged.get("left", ""), time_engaged_right_s=engaged.get("right", ""),
            min_barrier_h_m="" if s["min_barrier_h_m"] is None else s["min_barrier_h_m"],
            qp_corrections=s["qp_corrections"], grasp_events=len(s["grasp_events"]),
            outcome=s["outcome"],
            completion_time_s="" if s["completion_time_s"] is None else s["completion_time_s"],
            safety_stops=s["safety_stops"], warnings=len(s.get("warnings", [])),
            params_sha256=s["params_sha256"])
        row.update({k: v for k, v in (s.get("replay_key") or {}).items() if k in INDEX_COLUMNS})
    return row


def _others(out_dir: Path, done: set[str]) -> list[dict[str, Any]]:
    """Index rows of the earlier replays in ``out_dir`` that this batch did not touch."""
    rows = []
    for p in sorted(out_dir.glob("*.summary.json")):
        name = p.name.removesuffix(".summary.json")
        if name in done or not all(q.exists() for q in output_paths(out_dir, name).all()):
            continue
        try:
            s = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError, UnicodeDecodeError):
            continue
        if isinstance(s, dict) and "messages_read" in s:
            rows.append(_row({"output": name, "trial": s.get("trial", name.split(".")[0]), "status": "ok",
                              "summary": s}))
    return rows


def _write_index(path: Path, rows: list[dict[str, Any]]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(INDEX_COLUMNS), lineterminator="\n")
    w.writeheader()
    for r in sorted(rows, key=lambda r: r["output"]):
        w.writerow(r)
    atomic_write_text(path, buf.getvalue())


#: modules the replay imports lazily (open3d alone takes seconds): imported once in the
#: fork server instead of once per worker
_PRELOAD = ("assistdlo.replay.run", "assistdlo.io.readers", "open3d", "foxglove", "rosbags.highlevel",
            "mcap.reader", "mcap_ros1.decoder", "mcap_ros2.decoder", "mcap_protobuf.decoder")


_WORKER = {"interrupted": False, "in_trial": False}


def _worker_sigint(signum: int, frame: Any) -> None:
    """A pool worker's SIGINT: interrupt the running trial, never the worker itself."""
    _WORKER["interrupted"] = True
    if _WORKER["in_trial"]:
        raise KeyboardInterrupt


def _worker_init() -> None:
    """Pool worker initializer (see :func:`_pool_job`)."""
    import signal

    signal.signal(signal.SIGINT, _worker_sigint)


def _pool_job(*args: Any) -> list[dict[str, Any]]:
    """:func:`sweep_job` in a pool worker, interruptible only inside the trial.

    A terminal's SIGINT reaches the whole process group. A worker that died of it
    between two trials would mark the pool broken, and the executor would then kill
    the other workers mid-trial (SIGTERM: no clean-up, temporary files left). So a
    worker raises KeyboardInterrupt only inside a trial (whose outputs then remove
    their temporary files) and, once interrupted, starts no further trial.
    """
    if _WORKER["interrupted"]:
        raise KeyboardInterrupt
    _WORKER["in_trial"] = True
    try:
        return sweep_job(*args)
    finally:
        _WORKER["in_trial"] = False


def _submit_pool(workers: int) -> tuple[Callable[..., Future], Callable[[], None]]:
    import multiprocessing as mp

    # forkserver: workers fork from a clean server process (no threads of ours, e.g. the
    # progress bar); preloading the replay stack there makes each worker start in ms
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(list(_PRELOAD))
    # workers die with the batch (issue 16: a SIGKILLed parent orphaned them), then ignore SIGINT between trials
    ex = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=worker_init,
                             initargs=(os.getpid(), _worker_init))
    return ex.submit, lambda: ex.shutdown(wait=True, cancel_futures=True)


def replay_batch(trials: Iterable[str | Path], out_dir: str | Path, *,
                 mode: str | Sequence[str] = "sa-cbf",
                 params: Params, workers: int = 1, dask: str | None = None,
                 resume: bool = True, progress: bool = False,
                 topic_map: TopicMap | None = None, prompts: str | Path | None = None,
                 manifest: Manifest | None = None, roots: Sequence[str | Path] = (),
                 outcome: dict[str, Any] | None = None, images: bool = False, cache: str = "off",
                 cache_folder: str | Path | None = None, perception_workers: int = 1,
                 verify: bool = True, strict: bool = False) -> BatchResult:
    """Replay ``trials`` into ``out_dir`` and write ``out_dir/index.csv``.

    Parameters
    ----------
    mode : str or sequence of str
        One mode, a comma-separated list, ``'all'`` or a list: each trial is read
        and perceived once for all its modes that are not up to date (one
        :func:`sweep_job`), with one ``<trial>.<mode>.*`` set and one index row per mode.
    workers : int
        Worker processes (1: replay in this process). Ignored with ``dask``.
    dask : str, optional
        Address of a ``dask.distributed`` scheduler, e.g. ``tcp://host:8786``.
    resume : bool
        Skip trials whose outputs are complete and hold the same :func:`replay_key`.
    progress : bool
        Show a ``rich`` progress bar.
    prompts : path, optional
        One prompts file for every trial (default: each log's ``<stem>.prompts.json``).
    manifest : Manifest, optional
        Trial metadata per log, matched by :meth:`~assistdlo.io.trial.Manifest.match`
        against the logs' names and their paths relative to ``roots``.
    outcome : dict, optional
        ``start_s``/``end_s``/``outcome`` for every trial (see :func:`~assistdlo.replay.run.replay_trial`).
    images : bool
        Colour frames in the output MCAPs.
    cache, cache_folder, perception_workers, verify, strict
        As :func:`~assistdlo.replay.run.replay_trial` (every worker shares the cache folder).

    The batch holds ``out_dir``'s :func:`~assistdlo.io.procs.folder_lock` while it runs
    and first removes the temporaries a killed batch left there. Trials with the same
    file name in different folders are told apart by their path (:func:`batch_names`).
    """
    modes = parse_modes(mode)
    logs = [Path(t) for t in trials]
    names = batch_names(logs, roots)
    if not isinstance(workers, int) or workers < 1:
        raise InputError(f"workers must be an integer >= 1, got {workers!r}")
    out_dir = Path(out_dir)
    with folder_lock(out_dir):
        # nobody else writes here while we hold the lock: every temporary is a dead writer's
        remove_stale_temporaries(out_dir, 0)
        return _batch(logs, names, out_dir, modes, params, workers, dask, resume, progress, topic_map,
                      prompts, manifest, roots, outcome, images, cache, cache_folder, perception_workers,
                      verify, strict)


def _batch(logs: list[Path], names: list[str], out_dir: Path, modes: list[str], params: Params,
           workers: int, dask: str | None, resume: bool, progress: bool, topic_map: TopicMap | None,
           prompts: str | Path | None, manifest: Manifest | None, roots: Sequence[str | Path],
           outcome: dict[str, Any] | None, images: bool, cache: str, cache_folder: str | Path | None,
           perception_workers: int, verify: bool, strict: bool) -> BatchResult:
    """:func:`replay_batch` once the folder is locked."""
    res = BatchResult()
    rows: dict[Path, ManifestRow] = {}
    source = ""
    if manifest is not None:
        rows, res.unmatched_logs, res.unused_rows = manifest.match(logs, roots)
        source = f"manifest {manifest.path.name}"
    todo = []
    for log, trial in zip(logs, names, strict=True):
        row = rows.get(log)
        meta = dict(row.values) if row is not None else None
        src = f"{source} row {row.row}" if row is not None else source
        pending_modes, pending_keys = [], []
        log_sha = _sha256_of(log)  # once per log, not once per mode
        for m in modes:
            key = replay_key(log, m, params, topic_map, prompts, meta, outcome, images, log_sha)
            if resume and is_complete(log, out_dir, key, trial):
                name = f"{trial}.{m}"
                summary = json.loads(output_paths(out_dir, name).summary.read_text())
                res.rows.append(_row({"output": name, "trial": trial, "status": "ok",
                                      "summary": summary}))
                res.skipped.append(name)
            else:
                pending_modes.append(m)
                pending_keys.append(key)
        if pending_modes:
            todo.append((log, out_dir, pending_modes, params, topic_map, prompts, meta, src, outcome,
                         images, pending_keys, cache, cache_folder, perception_workers, verify, strict,
                         trial))

    def collect(results: list[dict[str, Any]]) -> None:
        for result in results:
            res.rows.append(_row(result))
            if result["status"] == "ok":
                res.replayed.append(result["output"])
            else:
                res.failed.append((result["output"], result["error"]))

    from rich.progress import Progress

    with Progress(disable=not progress, transient=False) as bar:
        task = bar.add_task(f"replay ({','.join(modes)})", total=len(todo))
        if dask:
            _run_dask(dask, todo, collect, lambda: bar.advance(task))
        elif workers == 1 or len(todo) <= 1:
            for job in todo:
                collect(sweep_job(*job))
                bar.advance(task)
        else:
            n = min(workers, len(todo))
            submit, shutdown = _submit_pool(n)
            try:
                # one trial per worker in flight: on SIGINT nothing queued is left to start
                jobs = iter(todo)
                running = {submit(_pool_job, *job) for job in itertools.islice(jobs, n)}
                while running:
                    done, running = wait(running, return_when=FIRST_COMPLETED)
                    for f in done:
                        collect(f.result())
                        bar.advance(task)
                    running |= {submit(_pool_job, *job) for job in itertools.islice(jobs, len(done))}
            finally:
                shutdown()
    res.failed.sort()
    res.index = out_dir / "index.csv"
    res.rows += _others(out_dir, {r["output"] for r in res.rows})
    _write_index(res.index, res.rows)
    return res


def _run_dask(address: str, todo: list[tuple], collect: Callable[[dict], None],
              advance: Callable[[], None]) -> None:
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError as err:  # pragma: no cover - dask is a dependency
        from assistdlo.errors import BackendUnavailable

        raise BackendUnavailable("--dask needs dask.distributed: pip install 'dask[distributed]'") from err
    try:
        client = Client(address, timeout="10s")
    except OSError as err:
        raise InputError(f"cannot connect to the Dask scheduler at {address!r}: {err}") from err
    try:
        futs = [client.submit(sweep_job, str(job[0]), str(job[1]), *job[2:5],
                              None if job[5] is None else str(job[5]), *job[6:12],
                              None if job[12] is None else str(job[12]), *job[13:], pure=False,
                              key=f"replay-{job[16]}-{'-'.join(job[2])}-{i}")
                for i, job in enumerate(todo)]
        for f in dask_completed(futs):
            collect(f.result())
            advance()
    finally:
        client.close()
