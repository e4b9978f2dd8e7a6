"""TF buffer: interpolation, chains and errors, against hand-computed transforms."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from assistdlo.errors import MissingTransformError
from assistdlo.io.decode import TransformSample
from assistdlo.io.tf import TFBuffer


def _s(t, parent, child, xyz, rotvec=(0, 0, 0)):
    return TransformSample(t, parent, child, np.asarray(xyz, float),
                           Rotation.from_rotvec(rotvec).as_quat())


def test_slerp_and_lerp_between_samples():
    buf = TFBuffer(max_gap_s=1.0)
    buf.add(_s(0.0, "world", "cam", [0, 0, 0], [0, 0, 0]))
    buf.add(_s(1.0, "world", "cam", [1, 2, 0], [0, 0, np.pi / 2]))
    T = buf.lookup("world", "cam", 0.25)
    # a quarter of the way: translation (0.25, 0.5, 0) and 22.5 deg about z
    np.testing.assert_allclose(T[:3, 3], [0.25, 0.5, 0.0], atol=1e-12)
    c, s = np.cos(np.pi / 8), np.sin(np.pi / 8)
    np.testing.assert_allclose(T[:3, :3], [[c, -s, 0], [s, c, 0], [0, 0, 1]], atol=1e-12)


def test_chain_composition_and_inverse():
    buf = TFBuffer()
    buf.add(_s(0.0, "world", "base", [0, 0, 0.5], [0, 0, np.pi / 2]), static=True)
    buf.add(_s(1.0, "base", "ee", [0.1, 0, 0]))
    buf.add(_s(1.2, "base", "ee", [0.3, 0, 0]))
    buf.add(_s(0.0, "ee", "cam", [0, 0, 0.05]), static=True)
    T = buf.lookup("world", "cam", 1.1)
    # base x (0.2 at t=1.1) is world y after the 90 deg yaw; z = 0.5 + 0.05
    np.testing.assert_allclose(T[:3, 3], [0.0, 0.2, 0.55], atol=1e-12)
    np.testing.assert_allclose(buf.lookup("cam", "world", 1.1), np.linalg.inv(T), atol=1e-12)
    # sibling lookup through the common ancestor
    buf.add(_s(0.0, "base", "table", [1, 0, 0]), static=True)
    np.testing.assert_allclose(buf.lookup("table", "ee", 1.0)[:3, 3], [-0.9, 0, 0], atol=1e-12)


def test_leading_slash_frames_are_the_same_frame():
    buf = TFBuffer()
    buf.add(_s(0.0, "/world", "/cam", [1, 0, 0]), static=True)
    np.testing.assert_allclose(buf.lookup("world", "cam", 5.0)[:3, 3], [1, 0, 0])


def test_out_of_range_names_frames_time_and_range():
    buf = TFBuffer()
    buf.add(_s(1.0, "world", "cam", [0, 0, 0]))
    buf.add(_s(1.2, "world", "cam", [0, 0, 0]))
    with pytest.raises(MissingTransformError, match=r"'cam' to 'world' at t=2\.000000 s.*"
                       r"from 1\.000000 to 1\.200000 s"):
        buf.lookup("world", "cam", 2.0)


def test_gap_unknown_frame_and_disconnected():
    buf = TFBuffer(max_gap_s=0.5)
    buf.add(_s(0.0, "world", "cam", [0, 0, 0]))
    buf.add(_s(2.0, "world", "cam", [0, 0, 0]))
    with pytest.raises(MissingTransformError, match=r"2\.000 s gap"):
        buf.lookup("world", "cam", 1.0)
    np.testing.assert_allclose(buf.lookup("world", "cam", 2.0), np.eye(4))  # on a sample: fine
    with pytest.raises(MissingTransformError, match=r"frame 'nowhere' is unknown; known frames"):
        buf.lookup("world", "nowhere", 1.0)
    buf.add(_s(0.0, "map", "odom", [0, 0, 0]), static=True)
    with pytest.raises(MissingTransformError, match="not connected"):
        buf.lookup("world", "odom", 0.0)


def test_lookup_rotation_is_bit_identical_to_scipy_slerp():
    # the buffer's one-segment slerp must give exactly scipy's Slerp(t).as_matrix(), so
    # replays keep their bytes; random rotations, random and sample times, both ends included
    rng = np.random.default_rng(4)
    stamps = np.unique(rng.uniform(10.0, 14.0, 60))
    quats = rng.normal(size=(len(stamps), 4))
    buf = TFBuffer(max_gap_s=5.0)
    for t, q in zip(stamps, quats, strict=True):
        buf.add(TransformSample(float(t), "world", "cam", rng.normal(size=3), q))
    ref = Slerp(stamps, Rotation.from_quat(quats))
    times = np.concatenate([rng.uniform(stamps[0], stamps[-1], 400), stamps])
    for t in times.tolist():
        want = ref(t).as_matrix()
        got = buf.lookup("world", "cam", t)[:3, :3]
        assert got.tobytes() == want.tobytes(), t
