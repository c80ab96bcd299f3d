"""report.html shows the take (issue #27): the character in 3D drawn by the page's own script.

The renders' walk (cam1 + cam2 videos through graphs/video.yaml, as tests/test_output_agreement
runs it) is opened in headless Chromium (Debian's `chromium`) at two frames (`#frame=N`): the two
screenshots differ inside the 3D view, both show the skeleton's bones (their exact colours), and
the page fetches nothing. Skips without Chromium, ../shared or MediaPipe. take_data's shapes and
errors are checked everywhere.
"""
from __future__ import annotations

import json
import re
import shutil
import subprocess

import numpy as np
import pytest

from tests.test_output_agreement import walk_run  # noqa: F401  (the fixture: one run of the walk)
from viz.take_view import TakeDataError, take_data
from viz.video import SIDE_COLOURS

BACKGROUND = (40, 34, 30)                                  # the view's #1e2228, BGR
BONES = {s: SIDE_COLOURS[s] for s in ("left", "right")}   # the video's colours, BGR as cv2 reads the PNG


def test_take_data_packs_the_take_and_names_what_is_wrong():
    t = np.arange(4) / 30.0
    pos = np.zeros((4, 2, 3))
    pos[:, 1, 1] = 1.0
    pos[2, 1] = np.nan
    take = take_data(t, pos, ["Hips", "Head"], [-1, 0], contacts=np.array([[1, 0], [1, np.nan], [0, 0], [0, 1]]),
                     point_words={"Head": ["ok", "missing", "held", "ok"]})
    assert take["fps"] == pytest.approx(30.0) and take["pos"][0] == [0, 0, 0, 0, 1000, 0]
    assert take["pos"][2][3:] == [None, None, None]
    rows = {r["name"]: [take["words"][c] for c in r["codes"]] for r in take["rows"]}
    assert rows["LeftFoot planted"] == ["planted", "planted", "not planted", "not planted"]
    assert rows["RightFoot planted"] == ["not planted", "unknown", "not planted", "planted"]
    assert rows["Head"] == ["ok", "missing", "held", "ok"]
    json.dumps(take, allow_nan=False)                      # plain JSON: no NaN for the page to choke on
    with pytest.raises(TakeDataError, match=r"positions must be \(4, 2, 3\)"):
        take_data(t, pos[:, :1], ["Hips", "Head"], [-1, 0])
    with pytest.raises(TakeDataError, match="point 'Head' has 3 words for 4 frames"):
        take_data(t, pos, ["Hips", "Head"], [-1, 0], point_words={"Head": ["ok"] * 3})
    with pytest.raises(TakeDataError, match="parents"):
        take_data(t, pos, ["Hips", "Head"], [-1, 5])


def _screenshot(page, frame, tmp_path):
    """A headless Chromium screenshot of `page` opened at `frame` (BGR array)."""
    import cv2

    shot = tmp_path / f"frame{frame}.png"
    cmd = [shutil.which("chromium"), "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
           "--disable-component-update", "--disable-sync", "--no-first-run",
           f"--user-data-dir={tmp_path / f'profile{frame}'}", "--window-size=1200,1000",
           f"--screenshot={shot}", f"{page.as_uri()}#frame={frame}"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    assert res.returncode == 0 and shot.is_file(), (res.stdout + res.stderr)[-2000:]
    return cv2.imread(str(shot))


def test_the_report_plays_the_walk_in_3d_in_chromium(walk_run, tmp_path):  # noqa: F811
    if shutil.which("chromium") is None:
        pytest.skip("Debian's chromium is not installed (apt-get install -y chromium)")
    page = walk_run / "report.html"
    text = page.read_text()
    # Everything in the one file: no script, style or image from elsewhere.
    assert not re.search(r"""(src|href)\s*=\s*["']?\s*(https?:|//)""", text, re.I)
    assert "<canvas" in text and 'id="take-data"' in text
    shots = {f: _screenshot(page, f, tmp_path) for f in (10, 70)}
    masks = {}
    for f, img in shots.items():
        bg = np.all(img == BACKGROUND, axis=2)
        ys, xs = np.nonzero(bg)
        assert len(ys) > 100_000, f"frame {f}: no 3D view on the page"
        view = img[ys.min():ys.max() + 1, xs.min():xs.max() + 1]
        bones = {s: np.all(view == c, axis=2) for s, c in BONES.items()}
        for s, m in bones.items():
            assert m.sum() >= 40, f"frame {f}: the {s} side's bones are not drawn ({m.sum()} px)"
        masks[f] = bones["left"] | bones["right"]
    # Two frames of a walk: the skeleton is elsewhere in the view.
    assert masks[10].shape == masks[70].shape
    assert (masks[10] ^ masks[70]).sum() >= 100, (masks[10] ^ masks[70]).sum()
