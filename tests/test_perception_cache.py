"""The perception cache on its own: folder conventions, keys, exact round trip, misses, concurrent writers."""

from __future__ import annotations

import threading
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from assistdlo.params import load_params
from assistdlo.perception.fusion import RopeFusion
from assistdlo.perception.traverse import Crossing
from assistdlo.replay.perception_cache import (
    CachedFusion,
    FrameRecord,
    PerceptionRecord,
    RecordingFusion,
    cache_dir,
    cache_key,
    cache_path,
    load_record,
    save_record,
)

PARAMS = load_params()
TOPICS = {"cameras": {"left": "/l"}}


def test_cache_folder_follows_the_environment_and_platform_conventions(monkeypatch, tmp_path):
    monkeypatch.setenv("ASSISTDLO_CACHE", str(tmp_path / "mine"))
    assert cache_dir() == tmp_path / "mine"
    monkeypatch.delenv("ASSISTDLO_CACHE")
    monkeypatch.setattr("sys.platform", "linux")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "assistdlo"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/is/ignored")  # XDG: relative paths are invalid
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache_dir() == tmp_path / "home" / ".cache" / "assistdlo"
    monkeypatch.setattr("sys.platform", "darwin")
    assert cache_dir() == tmp_path / "home" / "Library" / "Caches" / "assistdlo"


def test_the_key_covers_what_perception_depends_on_and_nothing_else(tmp_path):
    base = cache_key(["a" * 64], PARAMS, TOPICS, None)
    assert cache_key(["a" * 64], PARAMS, TOPICS, None) == base
    changed = [
        cache_key(["b" * 64], PARAMS, TOPICS, None),
        cache_key(["a" * 64], replace(PARAMS, perception=replace(PARAMS.perception, contour_step_px=4)),
                  TOPICS, None),
        cache_key(["a" * 64], replace(PARAMS, replay=replace(PARAMS.replay, tf_max_gap_s=0.25)), TOPICS, None),
        cache_key(["a" * 64], PARAMS, {"cameras": {"left": "/other"}}, None),
    ]
    prompts = tmp_path / "p.json"
    prompts.write_text("[]")
    changed.append(cache_key(["a" * 64], PARAMS, TOPICS, prompts))
    assert len({k["key_sha256"] for k in changed} | {base["key_sha256"]}) == len(changed) + 1
    # assistance parameters do not change what perception produced: one entry for every mode
    other_assist = replace(PARAMS, sa_cbf=replace(PARAMS.sa_cbf, zeta_m=PARAMS.sa_cbf.zeta_m * 2))
    assert cache_key(["a" * 64], other_assist, TOPICS, None) == base
    assert cache_path(base, tmp_path).name == f"perception-{base['key_sha256']}.parquet"


def _fused(rng: np.random.Generator, fusion: RopeFusion) -> list:
    """Feed random clouds of two cameras to ``fusion``; the states at times around them."""
    states = []
    t = 10.0
    for i in range(12):
        cam = ("left", "right")[i % 2]
        t += rng.uniform(0.05, 0.7)  # some gaps exceed the 1 s timeout together
        pts = rng.normal(0.0, 0.05, (int(rng.integers(0, 40)), 3)) + np.array([0.5, 0.0, 0.1])
        crossings = (Crossing((1.5, 2.25), (0, 0), (3, 9), None),) if i % 3 == 0 else ()
        fusion.add(cam, t, pts, crossings=crossings, implausible=i == 7)
        if i == 5:
            fusion.add(cam, t, pts[:3])  # the same stamp again: another cloud, another state
        states += [fusion.state(t + dt) for dt in (0.0, 0.4, 1.2)]
    return states


def test_cached_fusion_gives_the_recorded_states_exactly(tmp_path):
    rec = RecordingFusion(PARAMS.perception)
    expected = _fused(np.random.default_rng(0), rec)
    key = cache_key(["c" * 64], PARAMS, TOPICS, None)
    record = PerceptionRecord(key, states=rec.recorded, t_first=1.0, t_last=2.0, image_messages=7)
    record.frames.append(FrameRecord(3, 1.5, "left", 1.25, np.eye(4), True, np.ones((2, 3)),
                                     (Crossing((1.0, 2.0), (0, 1), (4, 5), 1),), True))
    save_record(record, tmp_path)
    back = load_record(key, tmp_path)
    assert back is not None and (back.t_first, back.t_last, back.image_messages) == (1.0, 2.0, 7)
    f = back.frames[0]
    assert (f.after, f.t, f.camera, f.stamp, f.perceived, f.implausible) == (3, 1.5, "left", 1.25, True, True)
    assert f.crossings == record.frames[0].crossings and f.points_world.tobytes() == np.ones((2, 3)).tobytes()
    cached = CachedFusion(PARAMS.perception, back.states)
    got = _fused(np.random.default_rng(0), cached)
    assert cached.misses == 0
    assert len(got) == len(expected)
    for a, b in zip(got, expected, strict=True):
        assert a.coarse.tobytes() == b.coarse.tobytes() and a.fine.tobytes() == b.fine.tobytes()
        assert (a.stamp, a.sources, a.flags, a.crossings, a.implausible_cameras) == \
            (b.stamp, b.sources, b.flags, b.crossings, b.implausible_cameras)
    assert any("stale" in s.flags for s in expected) and any("implausible" in s.flags for s in expected)


def test_a_state_the_cache_lacks_is_fused_for_real():
    plain = _fused(np.random.default_rng(1), RopeFusion(PARAMS.perception))
    empty = CachedFusion(PARAMS.perception, {})
    got = _fused(np.random.default_rng(1), empty)
    assert empty.misses > 0
    assert [s.coarse.tobytes() for s in got] == [s.coarse.tobytes() for s in plain]


def test_damaged_or_foreign_files_are_misses_not_errors(tmp_path):
    key = cache_key(["d" * 64], PARAMS, TOPICS, None)
    assert load_record(key, tmp_path) is None  # absent
    path = save_record(PerceptionRecord(key), tmp_path)
    assert load_record(key, tmp_path) is not None
    path.write_bytes(path.read_bytes()[:100])  # truncated
    assert load_record(key, tmp_path) is None
    other = cache_key(["e" * 64], PARAMS, TOPICS, None)
    save_record(PerceptionRecord(other), tmp_path)
    cache_path(other, tmp_path).replace(path)  # right name, another key inside
    assert load_record(key, tmp_path) is None


def test_concurrent_writers_and_readers_see_whole_files(tmp_path):
    """Writers of one key race (batch workers); a reader only ever sees a complete file or none."""
    key = cache_key(["f" * 64], PARAMS, TOPICS, None)
    rec = RecordingFusion(PARAMS.perception)
    _fused(np.random.default_rng(2), rec)
    record = PerceptionRecord(key, states=rec.recorded)
    seen, errors = [], []
    stop = threading.Event()

    def write() -> None:
        try:
            for _ in range(5):
                save_record(record, tmp_path)
        except Exception as err:  # pragma: no cover - the test fails below
            errors.append(err)

    def read() -> None:
        while not stop.is_set():
            r = load_record(key, tmp_path)
            if r is not None:
                seen.append(len(r.states))

    reader = threading.Thread(target=read)
    reader.start()
    writers = [threading.Thread(target=write) for _ in range(4)]
    for w in writers:
        w.start()
    for w in writers:
        w.join()
    stop.set()
    reader.join()
    assert not errors
    assert seen and set(seen) == {len(record.states)}
    assert [p.name for p in Path(tmp_path).iterdir()] == [cache_path(key).name]  # no temporaries left


@pytest.mark.parametrize("bad", ["", "   "])
def test_an_empty_cache_variable_means_the_default(monkeypatch, bad):
    monkeypatch.setenv("ASSISTDLO_CACHE", bad)
    assert cache_dir().name in ("assistdlo", "Cache")


def test_a_change_to_the_perception_code_is_a_new_key(monkeypatch):
    import assistdlo.replay.perception_cache as pc

    base = cache_key(["a" * 64], PARAMS, TOPICS, None)
    assert base["code_sha256"] == pc.code_sha256() and len(base["code_sha256"]) == 64
    monkeypatch.setattr(pc, "code_sha256", lambda: "0" * 64)  # as after editing perception/trace.py
    assert cache_key(["a" * 64], PARAMS, TOPICS, None)["key_sha256"] != base["key_sha256"]


def test_the_least_recently_used_entries_go_beyond_the_size_limit(tmp_path):
    import os

    from assistdlo.replay.perception_cache import prune_cache

    keys = [cache_key([c * 64], PARAMS, TOPICS, None) for c in "abcd"]
    paths = [save_record(PerceptionRecord(k), tmp_path) for k in keys]
    for i, p in enumerate(paths):
        os.utime(p, (1000.0 + i, 1000.0 + i))  # a oldest ... d newest
    assert load_record(keys[0], tmp_path) is not None  # a hit makes 'a' the most recent
    size = paths[0].stat().st_size
    assert prune_cache(tmp_path, 0, keep=None) == []  # 0 = no limit
    removed = prune_cache(tmp_path, 2.5 * size, keep=paths[1])
    assert removed == [paths[2], paths[3]]  # oldest first; b is kept; a was just read
    assert paths[0].exists() and paths[1].exists()  # just used, and the one kept
    assert sum(p.stat().st_size for p in tmp_path.glob("*.parquet")) <= 2.5 * size


def test_poses_converted_in_one_call_equal_each_pose_from_matrix():
    from scipy.spatial.transform import Rotation

    from assistdlo.replay.perception_cache import _poses
    from assistdlo.types import Pose

    rng = np.random.default_rng(4)
    Ts = []
    for R in Rotation.random(64, random_state=5).as_matrix():
        T = np.eye(4)
        T[:3, :3] = R + rng.normal(0.0, 1e-7, (3, 3))  # not exactly orthonormal, as read back
        T[:3, 3] = rng.normal(size=3)
        Ts.append(T)
    for got, T in zip(_poses(Ts), Ts, strict=True):
        want = Pose.from_matrix(T)
        assert got.position.tobytes() == want.position.tobytes()
        assert got.quaternion.tobytes() == want.quaternion.tobytes()
    assert _poses([]) == []
