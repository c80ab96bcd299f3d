"""live_view: the character beside the camera images on a local page, as the take runs. The node in
this process is fed the render walk's first camera pairs and poses; the page, the picture and the
status are fetched over HTTP, and the page is loaded in headless Chromium (Debian's `chromium`;
skipped where it is not installed) whose screenshot must show the picture."""
from __future__ import annotations

import json
import shutil
import subprocess
import urllib.request

import numpy as np
import pytest

from motion.body.full import HUMANOID_JOINTS, FullBody
from msgs import StereoFrame
from nodes.ik_solver import body_pose_frame, full_body_text
from nodes.live_view import LiveView

cv2 = pytest.importorskip("cv2")


def video_frames(path, n):
    cap = cv2.VideoCapture(str(path))
    out = []
    while len(out) < n:
        ok, img = cap.read()
        if not ok:
            break
        out.append(img)
    cap.release()
    return out


def a_pose(t: float):
    """The default body walking on the spot: the arms swing, the elbows bent, facing the cameras' side."""
    rot = np.zeros((1, len(HUMANOID_JOINTS), 3))
    for name, sign in (("LeftArm", 1), ("RightArm", -1)):
        rot[0, HUMANOID_JOINTS.index(name), 2] = sign * (70 + 15 * np.sin(2 * np.pi * t))
    rot[0, HUMANOID_JOINTS.index("LeftForeArm"), 2] = -40
    return np.array([[0.0, 0.95, 1.25]]), rot


def get(url):
    with urllib.request.urlopen(url, timeout=10) as r:
        return r.status, r.headers.get("Content-Type"), r.read()


@pytest.fixture
def view(shared_data):
    walk = shared_data / "render" / "walk" / "videos"
    left, right = video_frames(walk / "cam1.mp4", 3), video_frames(walk / "cam2.mp4", 3)
    node = LiveView({"id": "view", "params": {"port": 0, "height": 240, "max_fps": 1000.0}})
    node.setup()
    try:
        yield node, left, right
    finally:
        node.on_end()


def feed(node, left, right, n=3):
    text = full_body_text(FullBody())
    for i in range(n):
        t = i / 30
        node.on_message("frames", StereoFrame(stamp=t, left=left[i], right=right[i], frame_index=i, source="test"))
        root, rot = a_pose(t)
        node.on_message("body", body_pose_frame([t], root, rot, np.ones((1, len(HUMANOID_JOINTS)), bool),
                                                np.zeros((1, len(HUMANOID_JOINTS)), np.uint8), text))


def test_the_page_the_picture_and_the_status_are_served_on_loopback(view):
    node, left, right = view
    assert node.url.startswith("http://127.0.0.1:")
    status, kind, waiting = get(node.url + "frame.jpg")
    assert status == 200 and kind == "image/jpeg"
    assert json.loads(get(node.url + "status.json")[2]) == {"poses": 0, "stamp": None, "url": node.url}
    feed(node, left, right)
    st = json.loads(get(node.url + "status.json")[2])
    assert st["poses"] == 3 and st["stamp"] == pytest.approx(2 / 30)
    img = cv2.imdecode(np.frombuffer(get(node.url + "frame.jpg?n=1")[2], np.uint8), cv2.IMREAD_COLOR)
    # left camera | the character (square) | right camera, all 240 high (640x480 -> 320x240)
    assert img.shape == (240, 320 + 240 + 320, 3)
    want_left = cv2.resize(left[2], (320, 240), interpolation=cv2.INTER_AREA).astype(int)
    want_right = cv2.resize(right[2], (320, 240), interpolation=cv2.INTER_AREA).astype(int)
    assert np.abs(img[:, :320].astype(int) - want_left).mean() < 4          # the pair of the pose's stamp
    assert np.abs(img[:, -320:].astype(int) - want_right).mean() < 4
    figure = img[:, 320:560]
    assert (np.abs(figure.astype(int) - np.median(figure.reshape(-1, 3), axis=0)).sum(axis=2) > 60).mean() > 0.01
    page = get(node.url)[2].decode()
    assert "/frame.jpg" in page and "<script src" not in page and "http" not in page.split("<script>")[1]
    with pytest.raises(urllib.error.HTTPError, match="404"):
        get(node.url + "nothing")


def test_a_pose_that_is_not_the_humanoid_skeleton_names_what_is_wrong(view):
    node, _, _ = view
    msg = body_pose_frame([0.0], [[0, 1, 0]], np.zeros((1, len(HUMANOID_JOINTS), 3)),
                          np.ones((1, len(HUMANOID_JOINTS)), bool), np.zeros((1, len(HUMANOID_JOINTS)), np.uint8), "")
    msg.joints = list(HUMANOID_JOINTS[:-1]) + ["Tail"]
    with pytest.raises(ValueError, match="body seq 0: joints .* not the humanoid skeleton"):
        node.on_message("body", msg)


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed (apt-get install chromium); .ci/run installs it")
def test_headless_chromium_shows_the_picture(view, tmp_path):
    node, left, right = view
    feed(node, left, right)
    _, _, jpeg = get(node.url + "frame.jpg")
    shot = tmp_path / "view.png"
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
           "--disable-component-update", "--disable-sync", "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}",
           "--window-size=1000,400", "--virtual-time-budget=3000", f"--screenshot={shot}", node.url]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert shot.exists(), (run.returncode, run.stderr[-2000:])
    page = cv2.imread(str(shot))
    picture = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    match = cv2.matchTemplate(page, picture, cv2.TM_CCOEFF_NORMED)
    assert match.max() > 0.9, match.max()     # the page shows the picture, whole and unscaled
    # and the status line was filled in by the page's own script (dark text background: a bright line)
    y, x = np.unravel_index(np.argmax(match), match.shape)
    assert y > 10 and (page[:y] > 150).any()
