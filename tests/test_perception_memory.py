"""Rope memory across field-of-view loss (RopeMemory in RopeFusion) and implausible clouds."""

from __future__ import annotations

import numpy as np
import pytest

from assistdlo.errors import InputError
from assistdlo.params import load_params
from assistdlo.perception.fusion import RopeFusion
from assistdlo.perception.memory import CameraView
from assistdlo.types import RopeState

MEM = load_params(overrides={"perception": {"memory_max_age_s": 5.0}}).perception


def _rope(x0: float, x1: float, n: int = 60) -> np.ndarray:
    x = np.linspace(x0, x1, n)
    return np.column_stack([x, np.zeros(n), np.full(n, 0.006)])


def _view(x_centre: float, depth: float = 0.5, half_width_px: int = 80) -> CameraView:
    """A camera 0.5 m above the table looking down at x_centre (fx 400 px, 160 x 120 image)."""
    K = np.array([[400.0, 0, 80], [0, 400.0, 60], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # optical z down onto the table
    T[:3, 3] = [x_centre, 0.0, 0.5]
    return CameraView(K, T, np.full((120, 2 * half_width_px), depth, np.float32))


def test_rope_out_of_view_is_remembered_and_aged_not_seen() -> None:
    f = RopeFusion(MEM)
    f.add("left", 0.0, _rope(-0.3, 0.3), _view(0.0))
    # 2 s later the camera looks at the right half only; the left half is outside its image
    f.add("left", 2.0, _rope(0.05, 0.3), _view(0.17))
    s = f.state(2.0)
    assert "remembered" in s.flags and not s.is_stale(2.0, 1.0)
    assert s.coarse[:, 0].min() > 0.04  # seen points: only what is in view now
    assert len(s.remembered) > 10 and s.remembered[:, 0].max() < 0.05
    np.testing.assert_allclose(s.remembered_age_s, 2.0)
    assert s.remembered.flags.writeable is False


def test_memory_forgets_a_place_seen_empty_and_after_the_age_limit() -> None:
    f = RopeFusion(MEM)
    f.add("left", 0.0, _rope(-0.3, 0.3), _view(0.0))
    # now a camera over the left half sees the table (0.5 m) where the rope was: it has gone
    f.add("right", 2.0, np.zeros((0, 3)), _view(-0.17))
    f.add("left", 2.0, _rope(0.05, 0.3), _view(0.17))
    s = f.state(2.0)
    fov = 80 / 400 * 0.494  # half the field of view on the table
    assert np.all(np.abs(s.remembered[:, 0] + 0.17) > fov - 0.011)
    # but a rope part hidden by something nearer stays remembered
    f2 = RopeFusion(MEM)
    f2.add("left", 0.0, _rope(-0.3, 0.3), _view(0.0))
    f2.add("right", 2.0, np.zeros((0, 3)), _view(-0.17, depth=0.3))
    f2.add("left", 2.0, _rope(0.05, 0.3), _view(0.17))
    assert len(f2.state(2.0).remembered) > len(s.remembered)
    # after memory_max_age_s nothing of the first sighting is left
    f.add("left", 6.0, _rope(0.05, 0.3), _view(0.17))
    assert len(f.state(6.0).remembered) == 0


def test_the_1s_timeout_still_applies_to_seen_points() -> None:
    f = RopeFusion(MEM)
    f.add("left", 0.0, _rope(-0.3, 0.3), _view(0.0))
    s = f.state(1.5)
    assert "stale" in s.flags and s.is_empty and len(s.remembered) > 0  # remembered, yet stale


def test_memory_is_off_by_default_as_in_the_paper() -> None:
    f = RopeFusion(load_params().perception)
    f.add("left", 0.0, _rope(-0.3, 0.3), _view(0.0))
    f.add("left", 2.0, _rope(0.05, 0.3), _view(0.17))
    s = f.state(2.0)
    assert len(s.remembered) == 0 and "remembered" not in s.flags


def test_implausible_cloud_is_not_fused_and_flagged() -> None:
    f = RopeFusion(load_params().perception)
    f.add("left", 0.0, _rope(-0.3, 0.3), implausible=True, crossings=("x",))
    s = f.state(0.0)
    assert s.is_empty and "implausible" in s.flags and s.implausible_cameras == ("left",)
    # an implausible mask's crossings cannot judge topology: none reported, n_crossings is None
    assert s.crossings == {} and s.n_crossings is None
    f.add("right", 0.0, _rope(-0.3, 0.3), crossings=("y", "z"))
    s = f.state(0.0)
    assert s.crossings == {"right": ("y", "z")} and s.n_crossings == 2


def test_rope_state_validates_remembered_points() -> None:
    with pytest.raises(InputError, match="remembered_age_s must be 2 finite ages"):
        RopeState(0.0, np.zeros((0, 3)), np.zeros((0, 3)), remembered=np.zeros((2, 3)),
                  remembered_age_s=np.zeros(3))
    with pytest.raises(InputError, match=r"RopeState\.remembered must be finite"):
        RopeState(0.0, np.zeros((0, 3)), np.zeros((0, 3)), remembered=np.full((1, 3), np.nan),
                  remembered_age_s=np.zeros(1))


def _write_rope_states(path, states) -> None:
    from assistdlo.io.foxglove_out import ReplayMcapWriter

    with ReplayMcapWriter(path) as w:
        for k, st in enumerate(states):
            w.rope(1_000_000_000 * (k + 1), st)


def test_replay_mcap_shows_remembered_points_apart_with_their_age(tmp_path) -> None:
    from assistdlo.io.readers import open_log

    seen = _rope(0.0, 0.1, 5)
    rem = _rope(0.2, 0.3, 4)
    age = np.array([1.5, 2.0, 3.0, 4.5])
    states = [RopeState(1.0, seen, seen),  # before memory holds anything: no /rope/remembered
              RopeState(2.0, seen, seen, remembered=rem, remembered_age_s=age),
              RopeState(3.0, seen, seen)]  # memory emptied: an empty cloud clears the display
    _write_rope_states(tmp_path / "m.mcap", states)
    with open_log(tmp_path / "m.mcap") as r:
        msgs = [m for m in r.messages() if m.topic == "/rope/remembered"]
        assert r.topics()["/rope/remembered"] == "foxglove.PointCloud"
    assert [m.log_time_ns for m in msgs] == [2_000_000_000, 3_000_000_000]
    pc = msgs[0].msg
    assert [f.name for f in pc.fields] == ["x", "y", "z", "age_s", "red", "green", "blue", "alpha"]
    rec = np.frombuffer(pc.data, dtype=[("xyza", "<f4", 4), ("rgba", "u1", 4)])
    assert pc.point_stride == 20 and len(rec) == 4
    np.testing.assert_allclose(rec["xyza"][:, :3], rem, atol=1e-7)
    np.testing.assert_allclose(rec["xyza"][:, 3], age, rtol=1e-6)
    # alpha falls with age: 255 for the newest, 0.25 * 255 for the oldest (linear in between)
    np.testing.assert_array_equal(rec["rgba"][:, 3], np.rint(255 * (1 - 0.75 * (age - 1.5) / 3.0)))
    assert len(msgs[1].msg.data) == 0


def test_replay_mcap_without_memory_writes_no_remembered_topic(tmp_path) -> None:
    from assistdlo.io.readers import open_log

    seen = _rope(0.0, 0.1, 5)
    _write_rope_states(tmp_path / "a.mcap", [RopeState(1.0, seen, seen), RopeState(2.0, seen, seen)])
    with open_log(tmp_path / "a.mcap") as r:
        assert sorted(r.topics()) == ["/rope/coarse", "/rope/fine"]
