"""Perceive once, assist many: what perception produced for a log, cached on disk.

Perception does not depend on the control mode: the rope and the images are
what was recorded. A replay (:mod:`assistdlo.replay.run`) records, per log,

* every camera frame event: where it sits among the log's other events (the
  number of non-frame events before it), its log time, camera, stamp and
  ``T_world_camera``, and, when perceived, the observation's fusion inputs
  (rope points in the task frame, crossings, the implausible flag);
* every fused :class:`~assistdlo.types.RopeState` control asked for, keyed by
  the (camera, stamp) pairs of the clouds it fused: coarse and fine points,
  sources, crossings and implausible cameras (its flags follow from those);
* the log's time range and the number of image messages;
* what the log's first pass found (:class:`~assistdlo.io.trial.Prepass`: mode
  changes, trial metadata, its message count), so a hit reads no first pass;

in one Parquet file (pyarrow, zstd) named by the SHA-256 of its key
(:func:`cache_key`: the logs' content hashes, the perception, sim and TF
parameters, the prompts file and images, the topic map, the package version
and a hash of the perception and decoding sources, so that a development
checkout never gets a stale hit). A cached replay reads only the non-image topics, and neither
decodes, traces nor fuses again (:class:`CachedFusion`): its MCAP and summary
are byte-identical to the uncached replay's.

The folder is ``$ASSISTDLO_CACHE``, else the platform's user cache folder
(``$XDG_CACHE_HOME/assistdlo``, ``~/.cache/assistdlo``; ``~/Library/Caches/
assistdlo`` on macOS; ``%LOCALAPPDATA%\\assistdlo\\Cache`` on Windows), shared by
every output folder. Concurrent batch workers are safe: a file is written to a
temporary name in the same folder and renamed over its content-addressed name
(:func:`~assistdlo.files.atomic_path`), so a reader sees a complete file or
none; two writers of one key write the same content. A file that cannot be
read or whose key differs is a miss (and is rewritten), never an error.

Rope memory (``perception.memory_max_age_s > 0``) needs each frame's depth and
mask at every state, so replays with it on do not use the cache (the timing
file says why).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from assistdlo.files import atomic_path
from assistdlo.io.trial import Prepass
from assistdlo.perception.fusion import RopeFusion
from assistdlo.perception.params import PerceptionParams
from assistdlo.replay.params import ReplayParams
from assistdlo.sim.params import SimParams
from assistdlo.types import Pose, RopeState

__all__ = [
    "CACHE_FORMAT",
    "CacheConfig",
    "CachedFusion",
    "FrameRecord",
    "Perceived",
    "PerceptionRecord",
    "RecordingFusion",
    "cache_dir",
    "cache_key",
    "cache_path",
    "code_sha256",
    "content_sha256",
    "digest",
    "load_record",
    "prompts_sha256",
    "prune_cache",
    "save_record",
]

#: bumped when the file layout changes (part of the key)
CACHE_FORMAT = 2


def cache_dir() -> Path:
    """The perception cache folder (see the module docstring); not created here."""
    env = os.environ.get("ASSISTDLO_CACHE", "").strip()
    if env:
        return Path(env).expanduser()
    if sys.platform == "win32":
        base = os.environ.get("LOCALAPPDATA") or str(Path.home() / "AppData" / "Local")
        return Path(base) / "assistdlo" / "Cache"
    if sys.platform == "darwin":
        return Path.home() / "Library" / "Caches" / "assistdlo"
    xdg = os.environ.get("XDG_CACHE_HOME", "").strip()
    return (Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".cache") / "assistdlo"


def digest(obj: Any) -> str:
    """SHA-256 of a JSON-able object (sorted keys)."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def content_sha256(path: str | Path) -> str:
    """Content hash of a file, or of a folder's files (relative names and contents)."""
    path = Path(path)
    h = hashlib.sha256()
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    for f in files:
        h.update(f.relative_to(path).as_posix().encode() if f != path else b"")
        with open(f, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()


def prompts_sha256(prompts: str | Path | None) -> str:
    """Hash of a prompts file and the reference images it names ('' without prompts)."""
    if prompts is None:
        return ""
    prompts = Path(prompts)
    h = hashlib.sha256(prompts.read_bytes())
    try:
        entries = json.loads(prompts.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError):
        entries = []  # replay reports the bad file itself
    for e in entries if isinstance(entries, list) else []:
        img = prompts.parent / str(e.get("image", "")) if isinstance(e, dict) else None
        if img is not None and img.is_file():
            h.update(img.read_bytes())
    return h.hexdigest()


#: the code whose output the cache holds: a change to any of these files (without a version bump,
#: e.g. in a development checkout) is a new key, never a stale hit
_CODE = ("perception", "io/decode.py", "io/trial.py", "io/tf.py", "io/readers.py", "replay/perception_cache.py",
         "replay/perception_source.py", "replay/perception_pool.py", "types.py", "params.py")


@functools.lru_cache(maxsize=1)
def code_sha256() -> str:
    """SHA-256 of the sources of the perception, decoding and fusion code (see ``_CODE``)."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for name in _CODE:
        p = root / name
        for f in sorted(p.rglob("*.py")) if p.is_dir() else [p]:
            if f.is_file():
                h.update(f.relative_to(root).as_posix().encode())
                h.update(f.read_bytes())
    return h.hexdigest()


class CacheConfig(Protocol):
    """The sections perception's output depends on (the aggregate ``Params`` is one)."""

    @property
    def perception(self) -> PerceptionParams: ...

    @property
    def sim(self) -> SimParams: ...

    @property
    def replay(self) -> ReplayParams: ...


def _plain(section: Any) -> dict[str, Any]:
    """A section's fields as a dict (tuples as lists, as ``Params.to_dict``)."""
    return {f.name: list(v) if isinstance(v := getattr(section, f.name), tuple) else v for f in fields(section)}


def cache_key(inputs_sha256: Sequence[str], params: CacheConfig, topics: dict[str, Any],
              prompts: str | Path | None) -> dict[str, Any]:
    """Everything perception's output depends on; ``key_sha256`` hashes the rest.

    Parameters
    ----------
    inputs_sha256 : sequence of str
        :func:`content_sha256` of each log of the trial, in order.
    topics : dict
        The topic map (``TopicMap.to_dict()``).
    """
    from assistdlo import __version__

    key = {
        "format": CACHE_FORMAT,
        "inputs_sha256": list(inputs_sha256),
        "perception_sha256": digest({"perception": _plain(params.perception), "sim": _plain(params.sim),
                                     "tf_max_gap_s": params.replay.tf_max_gap_s}),
        "topics_sha256": digest(topics),
        "prompts_sha256": prompts_sha256(prompts),
        "version": __version__,
        "code_sha256": code_sha256(),
    }
    key["key_sha256"] = digest(key)
    return key


def cache_path(key: dict[str, Any], folder: str | Path | None = None) -> Path:
    """The content-addressed file of ``key`` in ``folder`` (default :func:`cache_dir`)."""
    return Path(folder if folder is not None else cache_dir()) / f"perception-{key['key_sha256']}.parquet"


# ---------------------------------------------------------------------- records
@dataclass(frozen=True)
class Perceived:
    """What fusion takes from one camera's perception of one frame (picklable, no images)."""

    camera: str
    stamp: float
    points_world: np.ndarray
    crossings: tuple = ()
    implausible: bool = False
    view: Any = None  # CameraView, with rope memory on
    timings_s: dict[str, float] = field(default_factory=dict)

    @classmethod
    def from_observation(cls, obs: Any) -> Perceived:
        """From a :class:`~assistdlo.perception.pipeline.Observation`."""
        crossings = () if obs.traversal is None else tuple(obs.traversal.crossings)
        return cls(obs.camera, float(obs.stamp), obs.points_world, crossings, bool(obs.implausible),
                   obs.view, dict(obs.timings_s))

    def add_to(self, fusion: RopeFusion) -> None:
        """Fuse it (what ``RopeEstimator.add_observation`` does with the observation)."""
        fusion.add(self.camera, self.stamp, self.points_world, view=self.view, crossings=self.crossings,
                   implausible=self.implausible)


@dataclass(frozen=True)
class FrameRecord:
    """One camera frame event of a log and, when perceived, its fusion inputs.

    Attributes
    ----------
    after : int
        Non-frame events of the log that come before this frame.
    t, stamp : float
        Log time and header stamp, seconds.
    T_world_camera : ndarray, shape (4, 4)
    perceived : bool
        False for a camera replay does not perceive (no observation).
    points_world : ndarray, shape (K, 3)
        The observation's rope points, task frame, metres.
    crossings : tuple of Crossing
    implausible : bool
    pose_world_camera : Pose, optional
        ``T_world_camera`` as a pose (:func:`load_record` converts every frame in one call).
    """

    after: int
    t: float
    camera: str
    stamp: float
    T_world_camera: np.ndarray
    perceived: bool = False
    points_world: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    crossings: tuple = ()
    implausible: bool = False
    pose_world_camera: Pose | None = None


@dataclass
class PerceptionRecord:
    """What perception produced for one log (see the module docstring)."""

    key: dict[str, Any]
    frames: list[FrameRecord] = field(default_factory=list)
    states: dict[tuple, RopeState] = field(default_factory=dict)
    t_first: float | None = None
    t_last: float | None = None
    image_messages: int = 0
    #: what the image topics' audits found: ``{"stamps": {topic: counts}, "corrupt": {topic: n}}``
    audit: dict[str, Any] = field(default_factory=dict)
    #: the log's first pass (mode changes, metadata, message count)
    prepass: Prepass | None = None


def _crossings_json(crossings: Sequence[Any]) -> list[list[Any]]:
    return [[float(c.pixel_uv[0]), float(c.pixel_uv[1]), int(c.paths[0]), int(c.paths[1]),
             int(c.positions[0]), int(c.positions[1]), None if c.over is None else int(c.over)]
            for c in crossings]


def _crossings_from(rows: list[list[Any]]) -> tuple:
    from assistdlo.perception.traverse import Crossing

    return tuple(Crossing((u, v), (p0, p1), (q0, q1), over) for u, v, p0, p1, q0, q1, over in rows)


class _KeyedFusion(RopeFusion):
    """:class:`RopeFusion` that names each fused state by its clouds: ``((camera, stamp, n), ...)``.

    ``n`` counts the clouds a camera delivered, so two clouds of one camera with
    the same stamp never share a name.
    """

    def __init__(self, perception: PerceptionParams) -> None:
        super().__init__(perception)
        self._n: dict[str, int] = {}
        self._named: tuple[tuple[str, float, int], ...] = ()  # every held cloud's name, camera order

    def add(self, camera: str, stamp: float, points_world: np.ndarray, **kw: Any) -> None:
        held = self._clouds.get(camera)
        super().add(camera, stamp, points_world, **kw)
        if self._clouds.get(camera) is not held:  # stored (an older cloud is ignored)
            self._n[camera] = self._n.get(camera, 0) + 1
            self._named = tuple((c, float(v[0]), self._n[c]) for c, v in sorted(self._clouds.items()))

    def _key(self, now: float) -> tuple:
        """The name of ``state(now)``'s clouds (the same selection as :meth:`RopeFusion.state`)."""
        timeout, now = self.pp.point_cloud_timeout_s, float(now)
        return tuple(name for name in self._named if now - name[1] <= timeout)

    def reset(self) -> None:
        super().reset()
        self._n.clear()
        self._named = ()


class RecordingFusion(_KeyedFusion):
    """Fusion that keeps every fused state it computed, by its clouds' name."""

    def __init__(self, perception: PerceptionParams) -> None:
        super().__init__(perception)
        self.recorded: dict[tuple, RopeState] = {}

    def state(self, now: float) -> RopeState:
        st = super().state(now)
        key = self._key(now)
        if key:
            self.recorded.setdefault(key, st)
        return st


class CachedFusion(_KeyedFusion):
    """Fusion that answers from cached fused states (no voxel grid, no open3d).

    Clouds are still added (cheap, and they keep the timeout and stale logic
    exact); a state whose clouds the cache does not hold is fused for real.

    Attributes
    ----------
    misses : int
        States that had to be fused (0 on a complete cache).
    """

    def __init__(self, perception: PerceptionParams, states: dict[tuple, RopeState]) -> None:
        super().__init__(perception)
        self._states = states
        self.misses = 0
        # (now, the held clouds' names, the cached state): a replay asks for one step's state up
        # to four times (the step, its audit, the scene, the observation), all at one time
        self._last: tuple[float, tuple, RopeState] | None = None

    def state(self, now: float) -> RopeState:
        last = self._last
        if last is not None and last[0] == now and last[1] is self._named:
            return last[2]
        key = self._key(now)
        if key:
            st = self._states.get(key)
            if st is not None:
                self._last = (now, self._named, st)
                return st
            self.misses += 1
        return super().state(now)

    def reset(self) -> None:
        super().reset()
        self._last = None


# ---------------------------------------------------------------------- Parquet
_FLOAT_LISTS = ("T_world_camera", "points", "fine")


def _float_lists(arrays: list[np.ndarray | None]) -> Any:
    """One Arrow ``list<double>`` column from per-row arrays (None: a null row), without Python floats."""
    import pyarrow as pa

    flat = [np.zeros(0) if x is None else np.asarray(x, dtype=np.float64).reshape(-1) for x in arrays]
    offsets = np.zeros(len(flat) + 1, dtype=np.int32)
    np.cumsum([len(x) for x in flat], out=offsets[1:])
    values = np.concatenate(flat) if flat else np.zeros(0)
    mask = pa.array([x is None for x in arrays], type=pa.bool_())
    return pa.ListArray.from_arrays(pa.array(offsets), pa.array(values), mask=mask)


def _rows_of(column: Any, width: int) -> list[np.ndarray]:
    """Per-row float arrays of shape (-1, width) of a ``list<double>`` column (null rows: empty)."""
    arr = column.combine_chunks()
    offsets = arr.offsets.to_numpy()
    values = arr.values.to_numpy(zero_copy_only=False)
    return [values[offsets[i]:offsets[i + 1]].reshape(-1, width) for i in range(len(arr))]


def save_record(record: PerceptionRecord, folder: str | Path | None = None) -> Path:
    """Write ``record`` atomically to its content-addressed file; returns the path."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    rows: dict[str, list[Any]] = {k: [] for k in (
        "kind", "after", "t", "camera", "stamp", "T_world_camera", "perceived", "points",
        "crossings", "implausible", "state_key", "fine", "implausible_cameras")}  # one entry per row

    def add(**kv: Any) -> None:
        for k in rows:
            rows[k].append(kv.get(k))

    for f in record.frames:
        add(kind="frame", after=f.after, t=f.t, camera=f.camera, stamp=f.stamp,
            T_world_camera=f.T_world_camera, perceived=f.perceived, points=f.points_world,
            crossings=json.dumps(_crossings_json(f.crossings)), implausible=f.implausible)
    for key, st in record.states.items():
        add(kind="state", stamp=st.stamp, points=st.coarse, fine=st.fine,
            state_key=json.dumps([list(k) for k in key]),
            crossings=json.dumps({c: _crossings_json(x) for c, x in sorted(st.crossings.items())}),
            implausible_cameras=list(st.implausible_cameras))
    f64s = pa.list_(pa.float64())
    schema = pa.schema([
        ("kind", pa.string()), ("after", pa.int64()), ("t", pa.float64()), ("camera", pa.string()),
        ("stamp", pa.float64()), ("T_world_camera", f64s), ("perceived", pa.bool_()), ("points", f64s),
        ("crossings", pa.string()), ("implausible", pa.bool_()), ("state_key", pa.string()),
        ("fine", f64s), ("implausible_cameras", pa.list_(pa.string())),
    ], metadata={"assistdlo": json.dumps({
        "key": record.key, "t_first": record.t_first, "t_last": record.t_last,
        "image_messages": record.image_messages, "audit": record.audit,
        "prepass": None if record.prepass is None else record.prepass.to_json()})})
    columns = {k: (_float_lists(v) if k in _FLOAT_LISTS else pa.array(v, type=schema.field(k).type))
               for k, v in rows.items()}
    table = pa.Table.from_arrays(list(columns.values()), schema=schema)
    path = cache_path(record.key, folder)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd")
    return path


def prune_cache(folder: str | Path | None, max_bytes: float, keep: Path | None = None) -> list[Path]:
    """Remove the least recently used entries until the folder holds at most ``max_bytes``.

    ``keep`` (the entry just written) is never removed; ``max_bytes <= 0`` removes nothing.
    A hit refreshes an entry's modification time, so "used" counts reads too. An
    entry that another process removes first, or reads while it goes, is a miss there.
    Returns the removed files.
    """
    if max_bytes <= 0:
        return []
    entries = []
    for p in Path(folder if folder is not None else cache_dir()).glob("perception-*.parquet"):
        try:
            st = p.stat()
        except OSError:
            continue
        entries.append((st.st_mtime, p.name, p, st.st_size))
    total = sum(e[3] for e in entries)
    removed = []
    for _, _, p, size in sorted(entries):
        if total <= max_bytes:
            break
        if keep is not None and p == keep:
            continue
        try:
            p.unlink()
        except OSError:
            continue
        total -= size
        removed.append(p)
    return removed


def _poses(Ts: list[np.ndarray]) -> list[Pose]:
    """``Pose.from_matrix`` of each (4, 4) transform, the rotations converted in one scipy call.

    scipy converts a stack matrix by matrix with the same arithmetic, so each pose is
    bit-identical to its own ``Pose.from_matrix`` (a test checks it); one call instead of
    one per frame is what a cached replay's camera transforms cost.
    """
    if not Ts:
        return []
    from scipy.spatial.transform import Rotation

    stack = np.stack(Ts)  # (F, 4, 4)
    quats = Rotation.from_matrix(stack[:, :3, :3]).as_quat()  # (F, 4) xyzw
    return [Pose(T[:3, 3], q) for T, q in zip(stack, quats, strict=True)]


def load_record(key: dict[str, Any], folder: str | Path | None = None) -> PerceptionRecord | None:
    """The cached record of ``key``, or None (absent, unreadable, or another key)."""
    path = cache_path(key, folder)
    if not path.is_file():
        return None
    with contextlib.suppress(OSError):
        os.utime(path)  # recently used (see prune_cache)
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path, use_threads=False)  # a small file: threads cost more than they give
        meta = json.loads(table.schema.metadata[b"assistdlo"])
        if meta.get("key") != key:
            return None
        cols = {k: table.column(k).to_pylist() for k in table.column_names if k not in _FLOAT_LISTS}
        T_rows, points, fines = (_rows_of(table.column(k), w) for k, w in
                                 (("T_world_camera", 4), ("points", 3), ("fine", 3)))
        prepass = None if meta.get("prepass") is None else Prepass.from_json(meta["prepass"])
    except (OSError, KeyError, ValueError, TypeError, pa.ArrowException):
        return None  # a damaged or foreign file is a miss; the replay rewrites it
    rec = PerceptionRecord(key, t_first=meta["t_first"], t_last=meta["t_last"],
                           image_messages=int(meta["image_messages"]), audit=dict(meta.get("audit") or {}),
                           prepass=prepass)
    poses = _poses([T for T, kind in zip(T_rows, cols["kind"], strict=True) if kind == "frame"])
    for i, kind in enumerate(cols["kind"]):
        pts = points[i]
        if kind == "frame":
            rec.frames.append(FrameRecord(
                int(cols["after"][i]), cols["t"][i], cols["camera"][i], cols["stamp"][i], T_rows[i],
                bool(cols["perceived"][i]), pts, _crossings_from(json.loads(cols["crossings"][i])),
                bool(cols["implausible"][i]), poses[len(rec.frames)]))
        else:
            skey = tuple((c, float(s), int(n)) for c, s, n in json.loads(cols["state_key"][i]))
            fine = fines[i]
            crossings = {c: _crossings_from(x) for c, x in json.loads(cols["crossings"][i]).items()}
            rec.states[skey] = RopeState(cols["stamp"][i], pts, fine, {c: s for c, s, _ in skey},
                                         crossings=crossings,
                                         implausible_cameras=tuple(cols["implausible_cameras"][i]))
    return rec
