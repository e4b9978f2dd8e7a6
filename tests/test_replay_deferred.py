"""Perception results apply when /assistdlo/perception_done says they became available."""

from __future__ import annotations

import numpy as np

from assistdlo.io.readers import open_log
from assistdlo.io.synthetic import write_synthetic_log
from assistdlo.replay.run import replay_trial


def test_rope_updates_at_perception_done_log_times(tmp_path):
    log = write_synthetic_log(tmp_path / "t.bag", "bag", seconds=0.5, seed=2)
    s = replay_trial(log.path, tmp_path / "out", mode="sa-cbf")
    assert s["observations"] == 5
    with open_log(log.path) as r:
        done = [m.log_time for m in r.messages(["/assistdlo/perception_done"])]
        frames = [m.log_time for m in r.messages(["/left_camera/color/image_raw"])]
    with open_log(tmp_path / "out" / "t.mcap") as r:
        rope = [m.log_time for m in r.messages(["/rope/fine"])]
        tf = [m.log_time for m in r.messages(["/tf"])]
    # the synthetic log delivers each result 20 ms after its frame
    np.testing.assert_allclose(np.array(done) - np.array(frames), 0.02, atol=1e-9)
    np.testing.assert_allclose(rope, done, atol=1e-9)
    np.testing.assert_allclose(tf, frames, atol=1e-9)  # camera poses at the image stamps
