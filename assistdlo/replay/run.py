"""Replay one logged trial through perception and assistance, deterministically.

Messages are fed in log-time order (:class:`~assistdlo.io.trial.TrialLog`) to
:class:`~assistdlo.replay.session.ReplaySession`, one handler per event kind:

* each wrist-camera frame goes through perception. If the log has
  ``/assistdlo/perception_done`` (recorded online), the result is applied at
  the log time of that message, as it was live; otherwise at once;
* each human input sample (``/vr/<arm>/pose``) makes one assistance step at its
  header stamp, with the arm's gripper command;
* ``--mode recorded`` follows ``/assistdlo/mode`` and takes the robot pose from
  ``/franka_<arm>/ee_pose``; a counterfactual mode (``pt``, ``va``, ``sa-lb``,
  ``sa-cbf``) assumes ideal tracking: the robot is where it was last commanded
  (the recorded pose until the first command).

Outputs in ``out_dir`` (each written atomically, the summary last), named
``<name>`` (the log's stem by default; ``assistdlo replay`` uses
``<trial>.<mode>`` so replays under several modes live side by side):

* ``<name>.mcap``: Foxglove MCAP (:mod:`assistdlo.io.foxglove_out`), byte-identical;
  with ``images=True`` also each perceived colour frame (``/camera/<camera>/image``,
  ``foxglove.CompressedImage``, JPEG);
* ``<name>.summary.json``: counts, engagement, barrier, QP, grasps, trial
  events and the trials they hold (:mod:`assistdlo.analysis.trialtable`), trial
  metadata with each field's source, ``recorded_mode``, ``counterfactual``
  (``--mode`` other than the recorded mode: the rope never responded to those
  commands; the outcome is the recorded events'), ``warnings`` (missing streams,
  unusable stamps, corrupt frames, an outcome that replaces the recorded events),
  and the audits of docs/reliability.md: ``frames_corrupt``/``frames_corrupt_by_topic``
  (skipped image messages), ``streams_missing`` (expected depth, camera_info and pose
  streams absent or empty), ``stamps`` (per topic: zero, non-finite, out-of-range and
  non-monotonic header stamps, receive-time fallbacks) and ``barrier``
  (:mod:`assistdlo.replay.barrier_audit`: every command against its step's and the last
  valid barrier, per cause); byte-identical;
* ``<name>.timing.json``: wall-clock latencies per stage; differs run to run.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import json
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from assistdlo.assist.arbitration import REASONS
from assistdlo.assist.modes import ALL_MODES, MODES
from assistdlo.errors import InputError, MissingTopicError, format_choices
from assistdlo.files import atomic_path
from assistdlo.io.foxglove_out import ReplayMcapWriter
from assistdlo.io.topics import TopicMap
from assistdlo.io.trial import OUTCOME_COLUMNS, TrialLog, meta_topic
from assistdlo.loop import AssistLoop
from assistdlo.params import Params, load_params
from assistdlo.replay.barrier_audit import BarrierAudit
from assistdlo.replay.perception_source import PerceptionSource
from assistdlo.replay.session import ModeRun, ReplaySession, barrier_mesh
from assistdlo.replay.summary import ReplayStats

__all__ = ["CACHE_MODES", "REPLAY_MODES", "SWEEP_ALL", "TrialOutputs", "barrier_mesh", "load_segmenters",
           "output_name", "output_paths", "parse_modes", "replay_sweep", "replay_trial", "trial_name"]

REPLAY_MODES = (*MODES, "recorded", "adaptive")
_WRIST = ("left", "right")


@dataclass(frozen=True)
class TrialOutputs:
    """The output files of one replayed trial."""

    mcap: Path
    summary: Path
    timing: Path

    def all(self) -> tuple[Path, Path, Path]:
        return (self.mcap, self.summary, self.timing)


#: the suffix of a recording still being written, or whose writer was killed (``S.mcap.partial``)
PARTIAL_SUFFIX = ".partial"


def trial_name(path: str | Path) -> str:
    """Name of a trial from its (first) log: the file stem or bag folder name (``S.mcap.partial`` -> ``S``)."""
    p = Path(path)
    if p.name.endswith(PARTIAL_SUFFIX) and len(p.name) > len(PARTIAL_SUFFIX):
        p = p.with_name(p.name[: -len(PARTIAL_SUFFIX)])
    return p.name if p.is_dir() else p.stem


def output_name(path: str | Path, mode: str) -> str:
    """Output name of a log replayed under ``mode``: ``<trial>.<mode>`` (modes side by side)."""
    return f"{trial_name(path)}.{mode}"


def output_paths(out_dir: str | Path, name: str) -> TrialOutputs:
    out = Path(out_dir)
    return TrialOutputs(out / f"{name}.mcap", out / f"{name}.summary.json", out / f"{name}.timing.json")


def load_segmenters(prompts: str | Path | None, cameras: Sequence[str], params: Params) -> dict | None:
    """One colour segmenter per camera from a prompts JSON file (None: unprompted)."""
    if prompts is None:
        return None
    from assistdlo.perception.segment import ColourModelSegmenter

    # one file, one model: build it once, and give each camera its own copy (tracking state)
    seg = ColourModelSegmenter.from_prompt_file(prompts, params.perception)
    return {c: copy.deepcopy(seg) for c in cameras}


def default_prompts(path: str | Path) -> Path | None:
    """``<stem>.prompts.json`` next to a log, if it exists."""
    p = Path(path)
    cand = p.parent / f"{trial_name(p)}.prompts.json"
    return cand if cand.exists() else None


def _params_digest(params: Params) -> str:
    return hashlib.sha256(json.dumps(params.to_dict(), sort_keys=True).encode()).hexdigest()


#: the four modes of ``--mode all`` (the paper's conditions)
SWEEP_ALL = MODES
#: ``cache`` values: read and write, recompute and write, neither
CACHE_MODES = ("use", "refresh", "off")


def parse_modes(spec: str | Sequence[str]) -> list[str]:
    """``'sa-cbf'``, ``'pt,va'``, ``'all'`` (the four paper modes) or a list -> mode names.

    Raises
    ------
    InputError
        An unknown or repeated mode.
    """
    items = [spec] if isinstance(spec, str) else list(spec)
    out: list[str] = []
    for item in items:
        for m in str(item).split(","):
            m = m.strip().lower()
            for one in (SWEEP_ALL if m == "all" else (m,)):
                if one not in REPLAY_MODES:
                    raise InputError(f"mode must be {format_choices(REPLAY_MODES)} or 'all' (a "
                                     f"comma-separated list sweeps several), got {m!r}")
                if one in out:
                    raise InputError(f"mode {one!r} is given twice in {spec!r}")
                out.append(one)
    if not out:
        raise InputError(f"no mode given in {spec!r}")
    return out


def replay_trial(paths: str | Path | Sequence[str | Path], out_dir: str | Path, *,
                 mode: str = "sa-cbf", params: Params | None = None,
                 topic_map: TopicMap | None = None, prompts: str | Path | None = None,
                 name: str | None = None, meta: dict[str, Any] | None = None,
                 meta_source: str = "manifest", outcome: dict[str, Any] | None = None,
                 images: bool = False, progress: bool = False,
                 key: dict[str, Any] | None = None, cache: str = "off",
                 cache_folder: str | Path | None = None, perception_workers: int = 1,
                 verify: bool = True, strict: bool = False) -> dict[str, Any]:
    """Replay one trial and write its outputs; returns the summary dict.

    Parameters
    ----------
    paths : path or sequence of paths
        The trial's log(s): ROS 1 bag, ROS 2 bag folder or MCAP.
    out_dir : path
        Output folder (created).
    mode : {'pt', 'va', 'sa-lb', 'sa-cbf', 'recorded', 'adaptive'}
        'recorded' follows the mode topic, or the trial's condition (``meta``
        or ``/trial/meta`` ``mode``) when the log has none.
    prompts : path, optional
        Colour-segmenter prompts JSON; defaults to ``<stem>.prompts.json`` beside the log.
    name : str, optional
        Trial name for the output files (default: the first log's stem).
    meta : dict, optional
        Trial metadata (a manifest row); wins over the log's ``/trial/meta``.
    meta_source : str
        Where ``meta`` came from (recorded per field in the summary).
    outcome : dict, optional
        ``start_s`` and optionally ``end_s`` and ``outcome`` (seconds from the
        log's first message) for a log without trial events; ``source`` names
        where they came from. Manifest columns of the same names also count.
    images : bool
        Also write each perceived colour frame as ``foxglove.CompressedImage`` (JPEG).
    progress : bool
        Show a ``rich`` progress bar (messages read).
    key : dict, optional
        The batch key of this replay (stored in the summary; see :mod:`assistdlo.replay.batch`).
    cache : {'off', 'use', 'refresh'}
        The perception cache (:mod:`assistdlo.replay.perception_cache`): 'use' reads a
        valid entry (else perceives and writes one), 'refresh' perceives and
        rewrites it, 'off' neither. The outputs are byte-identical either way;
        the timing file says whether the cache was used.
    cache_folder : path, optional
        Default :func:`~assistdlo.replay.perception_cache.cache_dir`.
    perception_workers : int
        Processes that decode and perceive frames (1: in this process); the
        outputs are byte-identical (:mod:`assistdlo.replay.perception_pool`).
    verify : bool
        Check the logs' checksums (MCAP chunk CRCs); False is ``--no-verify``.
    strict : bool
        Corrupt frames, unusable stamps and missing expected streams are errors,
        not warnings (``--strict``).

    Raises
    ------
    InputError
        Bad mode; :class:`~assistdlo.errors.BagFormatError` and subclasses for bad logs.
    """
    if mode not in REPLAY_MODES:
        raise InputError(f"mode must be {format_choices((*MODES, 'recorded'))}, got {mode!r} "
                         f"(or 'adaptive', VA blended towards SA-CBF by an online authority)")
    return replay_sweep(paths, out_dir, modes=[mode], params=params, topic_map=topic_map,
                        prompts=prompts, names=None if name is None else [name], meta=meta,
                        meta_source=meta_source, outcome=outcome, images=images, progress=progress,
                        keys=None if key is None else [key], cache=cache, cache_folder=cache_folder,
                        perception_workers=perception_workers, verify=verify, strict=strict)[0]


def replay_sweep(paths: str | Path | Sequence[str | Path], out_dir: str | Path, *,
                 modes: str | Sequence[str], params: Params | None = None,
                 topic_map: TopicMap | None = None, prompts: str | Path | None = None,
                 names: Sequence[str] | None = None, meta: dict[str, Any] | None = None,
                 meta_source: str = "manifest", outcome: dict[str, Any] | None = None,
                 images: bool = False, progress: bool = False,
                 keys: Sequence[dict[str, Any] | None] | None = None, cache: str = "off",
                 cache_folder: str | Path | None = None,
                 perception_workers: int = 1, verify: bool = True,
                 strict: bool = False, trial: str | None = None) -> list[dict[str, Any]]:
    """Replay one trial under several modes in one pass; returns one summary per mode.

    The log is read and perceived once; one :class:`~assistdlo.loop.AssistLoop`
    per mode runs on the same observation stream (one shared rope estimator) and
    writes its own MCAP, summary and timing file, each byte-identical (MCAP and
    summary) to a :func:`replay_trial` of that mode alone. ``modes`` is a list or
    a :func:`parse_modes` string; ``names`` and ``keys`` go with it (default
    names: :func:`output_name` of the first log, except for a single mode, whose
    default is the log's stem). ``trial`` is the summary's ``trial`` (default the log's
    :func:`trial_name`; a batch gives a unique name). Other parameters as :func:`replay_trial`.
    """
    params = params or load_params()
    if isinstance(paths, (str, Path)):
        paths = [paths]
    paths = [Path(p) for p in paths]
    modes = parse_modes(modes)
    if cache not in CACHE_MODES:
        raise InputError(f"cache must be {format_choices(CACHE_MODES)}, got {cache!r}")
    if not isinstance(perception_workers, int) or isinstance(perception_workers, bool) or \
            perception_workers < 1:
        raise InputError(f"perception workers must be an integer >= 1, got {perception_workers!r}")
    if names is None:
        names = [trial_name(paths[0])] if len(modes) == 1 else [output_name(paths[0], m) for m in modes]
    keys = list(keys) if keys is not None else [None] * len(modes)
    if len(names) != len(modes) or len(keys) != len(modes):
        raise InputError(f"give one name and one key per mode: {len(modes)} modes, {len(names)} "
                         f"names, {len(keys)} keys")
    prompts = prompts if prompts is not None else default_prompts(paths[0])
    opts = _Options(modes, topic_map, prompts, dict(meta or {}), meta_source, outcome, images,
                    progress, keys, cache, cache_folder, perception_workers, bool(verify), bool(strict),
                    trial or trial_name(paths[0]))
    wall0 = time.perf_counter()
    outs = [output_paths(out_dir, n) for n in names]
    # every output goes to a temporary file first; on success they are renamed (per
    # mode: mcap, timing, then summary, which marks a complete set); on any error or
    # interrupt every temporary file is removed
    with contextlib.ExitStack() as stack:
        tmps = [(stack.enter_context(atomic_path(o.summary)), stack.enter_context(atomic_path(o.timing)),
                 stack.enter_context(atomic_path(o.mcap))) for o in outs]
        results = _replay(paths, [t[2] for t in tmps], outs, list(names), params, opts)
        wall = time.perf_counter() - wall0
        for (tmp_summary, tmp_timing, _), (summary, timing) in zip(tmps, results, strict=True):
            timing["wall_s"] = wall
            timing["realtime_factor"] = summary["duration_s"] / wall
            _write(tmp_timing, json.dumps(timing, indent=2, sort_keys=True) + "\n")
            _write(tmp_summary, json.dumps(summary, indent=2, sort_keys=True) + "\n")
    return [s for s, _ in results]


@dataclass(frozen=True)
class _Options:
    modes: list[str]
    topic_map: TopicMap | None
    prompts: str | Path | None
    meta: dict[str, Any]
    meta_source: str
    outcome: dict[str, Any] | None
    images: bool
    progress: bool
    keys: list[dict[str, Any] | None]
    cache: str = "off"
    cache_folder: str | Path | None = None
    perception_workers: int = 1
    verify: bool = True
    strict: bool = False
    trial: str = ""


def _write(path: Path, text: str) -> None:
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())


def _trial_meta(log: TrialLog, opts: _Options) -> tuple[dict[str, Any], dict[str, str]]:
    """Metadata of the trial (manifest over /trial/meta) and each field's source."""
    topic = meta_topic(log.tm)
    meta = dict(log.meta)
    sources = dict.fromkeys(meta, f"topic {topic}")
    for k, v in opts.meta.items():
        if k in OUTCOME_COLUMNS or k == "log":
            continue
        meta[k] = v
        sources[k] = opts.meta_source
    return meta, sources


def _outcome_override(opts: _Options) -> dict[str, Any] | None:
    given = opts.outcome or {k: opts.meta[k] for k in OUTCOME_COLUMNS if k in opts.meta} or None
    if not given:
        return None
    src = given.get("source", opts.meta_source if not opts.outcome else "command line")
    end = given.get("end_s")
    return {"start_s": float(given["start_s"]), "end_s": None if end is None else float(end),
            "outcome": None if given.get("outcome") is None else str(given["outcome"]).lower(),
            "source": src}


def _missing_streams(log: TrialLog, mode: str, override: bool) -> list[str]:
    """One warning per expected stream the log lacks (the result may be incomplete)."""
    tm, have, out = log.tm, log.topics, []
    for c in log.cameras:
        if not log.has_depth[c]:
            out.append(f"camera {c!r}: no depth topic {log.image_topics[c][1]!r}, so every observation "
                       "of this camera is empty (no 3-D rope, the modes pass the human through)")
    for a in log.arms:
        if mode == "recorded" and tm.arms[a].robot_pose not in have:
            out.append(f"arm {a!r}: no robot pose topic {tm.arms[a].robot_pose!r}; --mode recorded "
                       "uses the human input as the robot pose")
        if tm.arms[a].gripper_cmd not in have and tm.arms[a].gripper_state not in have:
            out.append(f"arm {a!r}: no gripper topic ({tm.arms[a].gripper_cmd!r} or "
                       f"{tm.arms[a].gripper_state!r}): the gripper counts as open throughout")
    if tm.events not in have and not override:
        out.append(f"no trial events topic {tm.events!r}: the trial has no start or outcome (give "
                   "--start/--end/--outcome, or manifest columns start_s, end_s, outcome)")
    return out


def _mode_context(log: TrialLog, mode: str, meta: dict[str, Any], opts: _Options
                  ) -> tuple[list[tuple[float, str]], str | None, bool | None, list[str], Any]:
    """A mode's recorded-mode list, recorded mode, counterfactual flag, warnings and outcome override."""
    tm = log.tm
    condition = str(meta.get("mode", "")).strip().lower()
    modes = list(log.modes)
    if mode == "recorded":
        if not modes and condition in ALL_MODES:
            modes = [(0.0, condition)]  # the condition the participant had
        if not modes:
            raise MissingTopicError(f"{log.name}: --mode recorded needs the mode topic "
                                    f"{tm.mode!r}, which has no messages, or a known mode "
                                    f"{format_choices(MODES)} as the trial's 'mode' (manifest "
                                    f"or {meta_topic(tm)!r}); got {meta.get('mode')!r}")
        bad = sorted({m for _, m in modes} - set(ALL_MODES))
        if bad:
            raise InputError(f"{log.name}: topic {tm.mode!r} has mode(s) {bad}; valid modes "
                             f"are {format_choices(ALL_MODES)}")
    recorded = modes[0][1] if modes else (condition if condition in ALL_MODES else None)
    counterfactual = (None if recorded is None else
                      mode != "recorded" and any(m != mode for m in {recorded, *(m for _, m in modes)}))
    override = _outcome_override(opts)
    warnings = _missing_streams(log, mode, override is not None)
    if recorded is None:
        warnings.append(f"no mode topic {tm.mode!r} and no known trial 'mode': cannot tell "
                        "whether this replay is counterfactual")
    elif counterfactual:
        warnings.append(f"counterfactual: replayed under {mode}, recorded under {recorded}; the "
                        "rope never responded to these commands (the outcome is the recorded trial's)")
    return modes, recorded, counterfactual, warnings, override


def _replay(paths: list[Path], tmp_mcaps: list[Path], outs: list[TrialOutputs], names: list[str],
            params: Params, opts: _Options) -> list[tuple[dict[str, Any], dict[str, Any]]]:
    # a cache hit knows what the log's first pass finds: the log then reads no first pass
    source = PerceptionSource.lookup(paths, params, opts)
    with TrialLog(paths, params, opts.topic_map, verify=opts.verify, strict=opts.strict,
                  prepass=source.prepass) as log, contextlib.ExitStack() as writers:
        tm = log.tm
        meta, sources = _trial_meta(log, opts)
        contexts = [_mode_context(log, m, meta, opts) for m in opts.modes]
        cameras = [c for c in log.cameras if c in _WRIST] or list(log.cameras)
        # the prompt model is built only when frames are perceived (not on a cache hit)
        source.start(cameras, lambda: load_segmenters(opts.prompts, cameras, params), opts.perception_workers)
        estimator = source.estimator  # one rope estimate for every mode
        runs = []
        for mode, tmp, ctx in zip(opts.modes, tmp_mcaps, contexts, strict=True):
            loop = AssistLoop(params, ctx[0][0][1] if mode == "recorded" else mode, estimator=estimator)
            stats = ReplayStats(params)
            stats.modes = list(log.modes)
            out = writers.enter_context(ReplayMcapWriter(tmp, tm.world_frame, atomic=False,
                                                         reason_names=REASONS))
            runs.append(ModeRun(mode, loop, stats, out, BarrierAudit.from_params(params)))
        label = names[0] if len(names) == 1 else f"{trial_name(paths[0])} x {len(names)} modes"
        with _progress(opts.progress, label, log.counts) as advance:
            ReplaySession(log, runs, source, params.replay, opts.images).run(source.events(log), advance)
        t_first, t_last = source.time_range(log)
        messages_read = source.messages_read(log)
        source.finish(log)
        audit = _log_audit(log)
    results = []
    duration = float(t_last - t_first)
    _check_override(contexts[0][4], duration, log.name)
    for run, o, name, key, (_, recorded, counterfactual, warnings, override) in zip(
            runs, outs, names, opts.keys, contexts, strict=True):
        stats = run.stats
        warnings = warnings + audit["warnings"]
        if override and stats.events:
            warnings.append(f"{override['source']} replaces the {len(stats.events)} recorded trial "
                            f"event(s) on {log.tm.events!r}: the outcome is the given one, not the log's")
        if stats.observations and stats.empty_observations == stats.observations:
            warnings.append(f"all {stats.observations} observations were empty (no rope found): check "
                            "the depth stream and the prompts")
        summary = stats.summary(
            name=name, inputs=[p.name for p in paths], mode=run.mode, duration_s=duration,
            messages_read=messages_read, params_sha256=_params_digest(params),
            outputs={"mcap": o.mcap.name, "timing": o.timing.name},
            log_range_s=(t_first, t_last), override=override)
        summary.update(
            trial=opts.trial or trial_name(paths[0]), name=name, meta=meta, meta_sources=sources, recorded_mode=recorded,
            counterfactual=counterfactual,
            outcome_source=(override or {}).get("source") or ("recorded events" if stats.events else None),
            images=bool(opts.images), warnings=warnings, replay_key=key or {},
            frames_corrupt=audit["frames_corrupt"], frames_corrupt_by_topic=audit["frames_corrupt_by_topic"],
            streams_missing=audit["streams_missing"], stamps=audit["stamps"], barrier=run.barrier.report())
        timing = stats.timing(0.0, duration)
        timing.update(source.timing_info(), sweep_modes=list(opts.modes))
        results.append((summary, timing))
    return results


def _log_audit(log: TrialLog) -> dict[str, Any]:
    """What the log's audits found (docs/reliability.md): summary fields and warnings."""
    # a missing depth topic is already one of _missing_streams' warnings (what it means)
    warnings = [str(i) for i in log.stream_issues if not (i.role.endswith(" depth") and i.problem == "missing")]
    warnings += log.stamps.problems()
    if log.corrupt.total:
        by = ", ".join(f"{t!r} {n}" for t, n in sorted(log.corrupt.by_topic.items()))
        warnings.append(f"{log.corrupt.total} corrupt image message(s) skipped ({by})")
    return {"warnings": warnings, "frames_corrupt": log.corrupt.total,
            "frames_corrupt_by_topic": dict(sorted(log.corrupt.by_topic.items())),
            "streams_missing": [{"role": i.role, "topic": i.topic, "problem": i.problem}
                                for i in log.stream_issues],
            "stamps": log.stamps.report()}


def _check_override(override: dict[str, Any] | None, duration_s: float, where: str) -> None:
    """A given start or end must lie within the log; a success needs end after start."""
    if not override:
        return
    cli = override.get("source") == "command line"
    for key in ("start_s", "end_s"):
        v = override.get(key)
        if v is not None and v > duration_s + 1e-9:
            flag = f"--{key[:-2]}" if cli else f"{override.get('source')} column {key!r}"
            raise InputError(f"{where}: {flag} {v:g} s is past the log's end (the log is "
                             f"{duration_s:.3f} s long, from its first message)")
    end = override.get("end_s")
    if end is not None and override.get("outcome") == "success" and not end > override["start_s"]:
        raise InputError(f"{where}: a success needs the end after the start (got start "
                         f"{override['start_s']:g} s, end {end:g} s: a completion time of 0 s)")


@contextlib.contextmanager
def _progress(show: bool, name: str, total: int):
    """A ``rich`` bar over the messages read (yields ``advance(n_read)``; a no-op when hidden)."""
    if not show:
        yield lambda n: None
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    with Progress("{task.description}", BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  transient=True) as bar:
        task = bar.add_task(f"replay {name}", total=total if total > 0 else None)
        yield lambda n: bar.update(task, completed=n)
