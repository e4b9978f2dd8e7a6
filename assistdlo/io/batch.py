"""Batch replay: many trials on a process pool or a Dask cluster, resumable.

* :func:`find_trials` expands a folder (every ``.bag``, ``.mcap`` and ROS 2
  bag folder in it, recursively) or a glob pattern.
* :func:`replay_batch` replays the trials that are not already complete
  (all three outputs present and newer than the log and its prompts file),
  with a ``rich`` progress bar, on ``workers`` processes (1: in this process)
  or on an existing ``dask.distributed`` scheduler. One failing trial never
  stops the others: its one-line error goes into ``index.csv``.
* ``index.csv`` (one row per trial, sorted by name, written atomically) holds
  the main summary fields of every trial, replayed now or before.

Outputs are identical whatever the number of workers or the executor: each
trial is replayed by the same deterministic :func:`~assistdlo.io.replay.replay_trial`.
On an interrupt (SIGINT) pending trials are cancelled, running ones either
finish or remove their temporary files, and no index is written.
"""

from __future__ import annotations

import csv
import glob
import io
import json
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from assistdlo.errors import InputError
from assistdlo.files import atomic_write_text
from assistdlo.io.replay import default_prompts, output_paths, replay_trial, trial_name
from assistdlo.io.topics import TopicMap
from assistdlo.params import Params

__all__ = [
    "INDEX_COLUMNS",
    "BatchResult",
    "find_trials",
    "is_complete",
    "replay_batch",
    "replay_job",
]

INDEX_COLUMNS = (
    "trial", "status", "error", "mode", "duration_s", "messages_read", "frames_processed",
    "observations", "empty_observations", "time_engaged_left_s", "time_engaged_right_s",
    "min_barrier_h_m", "qp_corrections", "grasp_events", "outcome", "completion_time_s",
    "safety_stops", "params_sha256",
)


@dataclass
class BatchResult:
    """What a batch did: index rows, and which trials ran, were skipped or failed."""

    rows: list[dict[str, Any]] = field(default_factory=list)
    replayed: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)
    index: Path | None = None

    @property
    def ok(self) -> bool:
        return not self.failed


def _is_log(p: Path) -> bool:
    return (p.is_dir() and (p / "metadata.yaml").exists()) or (
        p.is_file() and p.suffix in (".bag", ".mcap"))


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


def _mtime(p: Path) -> float:
    if p.is_dir():
        return max([p.stat().st_mtime, *(c.stat().st_mtime for c in p.rglob("*"))])
    return p.stat().st_mtime


def is_complete(log: Path, out_dir: str | Path, prompts: str | Path | None = None) -> bool:
    """True when the trial's outputs all exist and are newer than its inputs."""
    outs = output_paths(out_dir, trial_name(log))
    if not all(p.exists() for p in outs.all()):
        return False
    prompt = Path(prompts) if prompts is not None else default_prompts(log)
    inputs = [log] + [p for p in [prompt] if p is not None]
    return min(p.stat().st_mtime for p in outs.all()) >= max(_mtime(p) for p in inputs)


def _one_line(err: BaseException, log: Path) -> str:
    text = " ".join(str(err).split()) or type(err).__name__
    if str(log) not in text and log.name not in text:
        text = f"{log}: {text}"
    return f"{type(err).__name__}: {text}"


def replay_job(log: str | Path, out_dir: str | Path, mode: str, params: Params,
               topic_map: TopicMap | None = None, prompts: str | Path | None = None) -> dict[str, Any]:
    """Replay one trial; never raises for a bad trial (status 'failed' + one-line error)."""
    log = Path(log)
    try:
        summary = replay_trial(log, out_dir, mode=mode, params=params, topic_map=topic_map,
                               prompts=prompts)
    except Exception as err:  # the batch boundary: one bad trial must not stop the others
        return {"trial": trial_name(log), "status": "failed", "error": _one_line(err, log)}
    return {"trial": trial_name(log), "status": "ok", "error": "", "summary": summary}


def _row(result: dict[str, Any]) -> dict[str, Any]:
    row = dict.fromkeys(INDEX_COLUMNS, "")
    row.update(trial=result["trial"], status=result["status"], error=result.get("error", ""))
    s = result.get("summary")
    if s:
        engaged = s.get("time_engaged_s", {})
        row.update(
            mode=s["mode"], duration_s=s["duration_s"], messages_read=s["messages_read"],
            frames_processed=sum(s["frames_processed"].values()), observations=s["observations"],
            empty_observations=s["empty_observations"],
            time_engaged_left_s=engaged.get("left", ""), time_engaged_right_s=engaged.get("right", ""),
            min_barrier_h_m="" if s["min_barrier_h_m"] is None else s["min_barrier_h_m"],
            qp_corrections=s["qp_corrections"], grasp_events=len(s["grasp_events"]),
            outcome=s["outcome"],
            completion_time_s="" if s["completion_time_s"] is None else s["completion_time_s"],
            safety_stops=s["safety_stops"], params_sha256=s["params_sha256"])
    return row


def _write_index(path: Path, rows: list[dict[str, Any]]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(INDEX_COLUMNS), lineterminator="\n")
    w.writeheader()
    for r in sorted(rows, key=lambda r: r["trial"]):
        w.writerow(r)
    atomic_write_text(path, buf.getvalue())


#: modules the replay imports lazily (open3d alone takes seconds): imported once in the
#: fork server instead of once per worker
_PRELOAD = ("assistdlo.io.replay", "assistdlo.io.readers", "open3d", "foxglove", "rosbags.highlevel",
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


def _pool_job(*args: Any) -> dict[str, Any]:
    """:func:`replay_job` in a pool worker, interruptible only inside the trial.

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
        return replay_job(*args)
    finally:
        _WORKER["in_trial"] = False


def _submit_pool(workers: int) -> tuple[Callable[..., Future], Callable[[], None]]:
    import multiprocessing as mp

    # forkserver: workers fork from a clean server process (no threads of ours, e.g. the
    # progress bar); preloading the replay stack there makes each worker start in ms
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(list(_PRELOAD))
    ex = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init)
    return ex.submit, lambda: ex.shutdown(wait=True, cancel_futures=True)


def replay_batch(trials: Iterable[str | Path], out_dir: str | Path, *, mode: str = "sa-cbf",
                 params: Params, workers: int = 1, dask: str | None = None,
                 resume: bool = True, progress: bool = False,
                 topic_map: TopicMap | None = None, prompts: str | Path | None = None) -> BatchResult:
    """Replay ``trials`` into ``out_dir`` and write ``out_dir/index.csv``.

    Parameters
    ----------
    workers : int
        Worker processes (1: replay in this process). Ignored with ``dask``.
    dask : str, optional
        Address of a ``dask.distributed`` scheduler, e.g. ``tcp://host:8786``.
    resume : bool
        Skip trials whose outputs are complete and newer than their inputs.
    progress : bool
        Show a ``rich`` progress bar.
    prompts : path, optional
        One prompts file for every trial (default: each log's ``<stem>.prompts.json``).
    """
    logs = [Path(t) for t in trials]
    names = [trial_name(p) for p in logs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"trial names must be unique within a batch (outputs are <name>.mcap); "
                         f"duplicates: {dup}")
    if not isinstance(workers, int) or workers < 1:
        raise InputError(f"workers must be an integer >= 1, got {workers!r}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    res = BatchResult()
    todo = []
    for log in logs:
        if resume and is_complete(log, out_dir, prompts):
            summary = json.loads(output_paths(out_dir, trial_name(log)).summary.read_text())
            res.rows.append(_row({"trial": trial_name(log), "status": "ok", "summary": summary}))
            res.skipped.append(trial_name(log))
        else:
            todo.append(log)

    def collect(result: dict[str, Any]) -> None:
        res.rows.append(_row(result))
        if result["status"] == "ok":
            res.replayed.append(result["trial"])
        else:
            res.failed.append((result["trial"], result["error"]))

    from rich.progress import Progress

    with Progress(disable=not progress, transient=False) as bar:
        task = bar.add_task(f"replay ({mode})", total=len(todo))
        if dask:
            _run_dask(dask, todo, out_dir, mode, params, topic_map, prompts, collect,
                      lambda: bar.advance(task))
        elif workers == 1 or len(todo) <= 1:
            for log in todo:
                collect(replay_job(log, out_dir, mode, params, topic_map, prompts))
                bar.advance(task)
        else:
            submit, shutdown = _submit_pool(min(workers, len(todo)))
            try:
                futs = [submit(_pool_job, log, out_dir, mode, params, topic_map, prompts)
                        for log in todo]
                for f in as_completed(futs):
                    collect(f.result())
                    bar.advance(task)
            finally:
                shutdown()
    res.failed.sort()
    res.index = out_dir / "index.csv"
    _write_index(res.index, res.rows)
    return res


def _run_dask(address: str, todo: list[Path], out_dir: Path, mode: str, params: Params,
              topic_map: TopicMap | None, prompts: str | Path | None,
              collect: Callable[[dict], None],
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
        futs = [client.submit(replay_job, str(log), str(out_dir), mode, params, topic_map,
                              None if prompts is None else str(prompts), pure=False, key=f"replay-{trial_name(log)}-{i}")
                for i, log in enumerate(todo)]
        for f in dask_completed(futs):
            collect(f.result())
            advance()
    finally:
        client.close()
