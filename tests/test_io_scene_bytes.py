"""The replay's ``/assist/scene`` in bytes: exactly the foxglove SDK's own encoding, and the same MCAP file.

:meth:`ReplayMcapWriter.scene_bytes` encodes the barrier mesh's vertices and
indices with numpy instead of one SDK ``Point3`` per vertex; the reference
here is the SDK building the whole message from objects (the writer's former
code) and its typed ``SceneUpdateChannel``.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from assistdlo.io.foxglove_out import (
    _BARRIER_RGBA,
    _GHOST_RGBA,
    _GHOST_SIZE_M,
    ReplayMcapWriter,
    _pose,
)
from assistdlo.types import Pose

fm = pytest.importorskip("foxglove.messages")
T_NS = 2_500_000_123


def sdk_scene(targets, mesh, clear_mesh=False, frame="world"):
    """The SceneUpdate built from SDK objects, every vertex a Point3 (the reference)."""
    ts = fm.Timestamp(T_NS // 1_000_000_000, T_NS % 1_000_000_000)
    entities, deletions = [], []
    for arm in sorted(targets):
        if targets[arm] is None:
            deletions.append(fm.SceneEntityDeletion(timestamp=ts, id=f"ghost_{arm}",
                                                    type=fm.SceneEntityDeletionType.MatchingId))
            continue
        r, g, b, a = _GHOST_RGBA[arm]
        cube = fm.CubePrimitive(pose=_pose(targets[arm]), size=fm.Vector3(x=_GHOST_SIZE_M[0], y=_GHOST_SIZE_M[1],
                                                                         z=_GHOST_SIZE_M[2]),
                                color=fm.Color(r=r, g=g, b=b, a=a))
        entities.append(fm.SceneEntity(timestamp=ts, frame_id=frame, id=f"ghost_{arm}", cubes=[cube]))
    if clear_mesh:
        deletions.append(fm.SceneEntityDeletion(timestamp=ts, id="barrier", type=fm.SceneEntityDeletionType.MatchingId))
    elif mesh is not None:
        vertices, triangles = mesh
        r, g, b, a = _BARRIER_RGBA
        tri = fm.TriangleListPrimitive(
            pose=_pose(Pose.identity()),
            points=[fm.Point3(x=x, y=y, z=z) for x, y, z in np.asarray(vertices, dtype=np.float64).tolist()],
            color=fm.Color(r=r, g=g, b=b, a=a), indices=np.asarray(triangles).ravel().tolist())
        entities.append(fm.SceneEntity(timestamp=ts, frame_id=frame, id="barrier", triangles=[tri]))
    return fm.SceneUpdate(deletions=deletions, entities=entities)


GHOST = Pose(np.array([0.41, -0.02, 0.0]), np.array([0.0, 0.0, 0.38268343, 0.92387953]))
# coordinates that proto3 leaves out (0.0, -0.0) or that need every byte (tiny, huge, negative)
coords = st.sampled_from([0.0, -0.0, 1e-300, -2.5, 0.731, 1e300, 5e-324])
vertex_arrays = arrays(np.float64, st.tuples(st.integers(0, 40), st.just(3)),
                       elements=st.one_of(coords, st.floats(-10, 10)))


@settings(max_examples=60, deadline=None)
@given(vertices=vertex_arrays, n_tri=st.integers(0, 30), seed=st.integers(0, 2**16),
       left=st.booleans(), right=st.booleans())
def test_scene_bytes_are_the_sdk_encoding(tmp_path_factory, vertices, n_tri, seed, left, right):
    rng = np.random.default_rng(seed)
    triangles = rng.integers(0, max(len(vertices), 1), size=(n_tri, 3))
    targets = {"left": GHOST if left else None, "right": GHOST if right else None}
    w = ReplayMcapWriter(tmp_path_factory.mktemp("s") / "x.mcap")
    mesh = (vertices, triangles)
    assert w.scene_bytes(T_NS, targets, mesh) == sdk_scene(targets, mesh).encode()
    assert w.scene_bytes(T_NS, targets, None) == sdk_scene(targets, None).encode()
    assert w.scene_bytes(T_NS, targets, mesh, clear_mesh=True) == sdk_scene(targets, mesh, True).encode()


def test_barrier_mesh_scene_file_is_the_sdk_file(tmp_path):
    """A real barrier mesh: the writer's MCAP equals one the SDK's typed channel writes from objects."""
    import foxglove

    from assistdlo.assist.barrier import HeightFieldBarrier
    from assistdlo.params import load_params
    from assistdlo.replay.session import barrier_mesh

    params = load_params()
    t = np.linspace(0.0, 1.0, 60)
    rope = np.column_stack([0.3 + 0.3 * t, 0.1 * np.sin(6 * t), np.full_like(t, 0.01)])
    mesh = barrier_mesh(HeightFieldBarrier.from_params(rope, params), rope, params.replay)
    assert len(mesh[0]) > 1000
    scenes = [({"left": GHOST, "right": None}, mesh), ({"left": GHOST, "right": GHOST}, None)]
    with ReplayMcapWriter(tmp_path / "writer.mcap") as w:
        for targets, m in scenes:
            w.scene(T_NS, targets, m)
    ctx = foxglove.Context()
    writer = foxglove.open_mcap(tmp_path / "sdk.mcap", context=ctx)
    channel = foxglove.channels.SceneUpdateChannel("/assist/scene", context=ctx)
    for targets, m in scenes:
        channel.log(sdk_scene(targets, m), log_time=T_NS)
    writer.close()
    assert (tmp_path / "writer.mcap").read_bytes() == (tmp_path / "sdk.mcap").read_bytes()
