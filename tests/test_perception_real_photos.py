"""`assistdlo perceive` on real photographs (scikit-image's bundled sample photos).

No rope photo can be downloaded here, so these check robustness on real camera
images of other scenes: real sensor noise, JPEG artefacts, odd sizes and
colour casts must give a valid trace JSON (possibly with few or no nodes),
never a crash. The retina photo has thin, curved, branching vessels: the
closest thing to cables among the bundled photos.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from assistdlo.cli import main

skimage = pytest.importorskip("skimage")
DATA = Path(skimage.__file__).parent / "data"
PHOTOS = ["retina.jpg", "rocket.jpg", "coffee.png", "chelsea.png", "hubble_deep_field.jpg"]


@pytest.mark.parametrize("name", PHOTOS)
def test_perceive_real_photo_writes_a_valid_trace(tmp_path, capsys, name):
    src = DATA / name
    if not src.exists():
        pytest.skip(f"{src} not shipped with this scikit-image")
    out = tmp_path / "trace.json"
    overlay = tmp_path / "overlay.png"
    assert main(["perceive", str(src), "--json", str(out), "--overlay", str(overlay)]) == 0
    doc = json.loads(out.read_text())
    import cv2

    h, w = cv2.imread(str(src)).shape[:2]
    nodes = np.asarray(doc["nodes_px"], dtype=float).reshape(-1, 2)
    assert np.all(np.isfinite(nodes))
    # Pixel centres are integers, so the image spans [-0.5, w - 0.5] x [-0.5, h - 0.5];
    # a Voronoi vertex between contour samples of the last row may sit on that edge.
    assert np.all((nodes[:, 0] >= -0.5) & (nodes[:, 0] <= w - 0.5))
    assert np.all((nodes[:, 1] >= -0.5) & (nodes[:, 1] <= h - 0.5))
    assert cv2.imread(str(overlay)).shape[:2] == (h, w)


def test_perceive_retina_with_prompts_on_a_vessel(tmp_path):
    # Two positive prompts on the large vessel leaving the optic disc (read off the
    # photo): the colour model must follow a thin curvilinear structure.
    src = DATA / "retina.jpg"
    if not src.exists():
        pytest.skip(f"{src} not shipped with this scikit-image")
    out = tmp_path / "trace.json"
    code = main(["perceive", str(src), "--prompt", "800,560", "--prompt", "760,600",
                 "--json", str(out)])
    assert code == 0
    doc = json.loads(out.read_text())
    assert isinstance(doc["nodes_px"], list)
