"""The renderer's files: skeleton frames and MP4, detection overlays, curve PNGs, HTML/text report."""
from __future__ import annotations

import re

import cv2
import numpy as np
import pytest

from motion.body.model import EFFECTORS, Character, forward_kinematics
from viz.plots import PlotInputError, plot_effector_curves, plot_joint_curves
from viz.report import ReportInputError, format_summary_text, write_report
from viz.video import (EFFECTOR_COLOURS, VideoInputError, camera_for_view, draw_detections,
                       render_skeleton_frame, write_skeleton_video)

CHARACTER = Character()


def walk(n=40, fps=30.0):
    """A synthetic walk forward (+Z) with swinging arms and legs."""
    t = np.arange(n) / fps
    w = 2 * np.pi
    j = np.zeros((n, 15))
    j[:, 1] = 1.55 + 0.02 * np.cos(2 * w * t)
    j[:, 2] = 1.3 * t
    j[:, 3], j[:, 6] = -90.0, -90.0          # arms swing in the sagittal plane
    j[:, 4] = -90 + 25 * np.sin(w * t)
    j[:, 7] = -90 - 25 * np.sin(w * t)
    j[:, 5], j[:, 8] = 20.0, 20.0
    for base, phase in ((9, np.pi), (12, 0.0)):
        j[:, base] = -90.0
        j[:, base + 1] = -90 + 25 * np.sin(w * t + phase)
        j[:, base + 2] = -np.clip(40 * np.sin(w * t + phase + 1.0), 0, None)
    return t, j


def t_pose():
    j = np.zeros(15)
    j[1] = 1.55
    j[3:6] = [0.0, 0.0, 0.0]          # left arm straight out along +X
    j[6:9] = [180.0, 0.0, 0.0]        # right arm straight out along -X
    j[9:12] = [0.0, -90.0, 0.0]       # legs straight down
    j[12:15] = [0.0, -90.0, 0.0]
    return j


def colour_near(img, xy, colour, radius=2, tol=40):
    """Whether some pixel within ``radius`` of xy has ``colour`` (BGR) within tol per channel."""
    x, y = int(round(xy[0])), int(round(xy[1]))
    patch = img[max(0, y - radius): y + radius + 1, max(0, x - radius): x + radius + 1].astype(int)
    return bool(np.any(np.all(np.abs(patch - np.array(colour)) <= tol, axis=-1)))


# --- skeleton frames ---------------------------------------------------------------------------

@pytest.mark.parametrize("view", ["front", "side", "three_quarter"])
def test_effectors_are_drawn_where_the_camera_projects_them(view):
    t, j = walk()
    row = j[10]
    img = render_skeleton_frame(row, CHARACTER, view, size=(400, 480))
    assert img.shape == (480, 400, 3) and img.dtype == np.uint8
    cam = camera_for_view(view, [row[0], 0.5 * (CHARACTER.head_height + 0.1), row[2]], (400, 480),
                          CHARACTER.head_height + 0.1)
    px, depth = cam.project(forward_kinematics(row, CHARACTER))
    assert np.all(depth > 0)
    assert np.all((px > 0) & (px < [400, 480])), "the character must be inside the frame"
    for k, name in enumerate(EFFECTORS[1:], start=1):
        assert colour_near(img, px[k], EFFECTOR_COLOURS[name]), f"{name} not drawn at {px[k]} in {view} view"


def test_front_view_shows_the_character_facing_the_viewer():
    img_cam = camera_for_view("front", [0, 0.8, 0], (480, 480), 1.65)
    pts = forward_kinematics(t_pose(), CHARACTER)
    px, _ = img_cam.project(pts)
    # The character faces +Z, towards the front camera: its left hand is on the image's right.
    assert px[1, 0] > px[0, 0] > px[2, 0]
    # The head is above the feet (image y grows downwards).
    assert px[0, 1] < px[3, 1] and px[0, 1] < px[4, 1]
    side = camera_for_view("side", [0, 0.8, 0], (480, 480), 1.65)
    ahead, _ = side.project(np.array([[0, 1.0, 0.5], [0, 1.0, -0.5]]))
    assert ahead[0, 0] > ahead[1, 0], "side view: forward (+Z) runs to the image's right"


def test_frames_differ_with_the_pose_and_tolerate_missing_values():
    t, j = walk()
    a = render_skeleton_frame(j[0], CHARACTER, "side")
    b = render_skeleton_frame(j[15], CHARACTER, "side")
    assert np.abs(a.astype(int) - b.astype(int)).mean() > 0.2
    broken = j[0].copy()
    broken[4] = np.nan                                     # one limb unknown: the rest is drawn
    c = render_skeleton_frame(broken, CHARACTER, "side")
    assert c.shape == a.shape and not np.array_equal(c, a)
    nothing = np.full(15, np.nan)
    d = render_skeleton_frame(nothing, CHARACTER, "front")
    assert d.shape == a.shape
    with pytest.raises(VideoInputError, match="shape"):
        render_skeleton_frame(j[0, :14], CHARACTER)
    with pytest.raises(VideoInputError, match="view"):
        render_skeleton_frame(j[0], CHARACTER, "top")


# --- detections on real camera images ----------------------------------------------------------

@pytest.fixture(scope="module")
def stereo_pair(shared_data):
    folder = shared_data / "stereo_chessboard"
    left = cv2.imread(str(folder / "left01.jpg"), cv2.IMREAD_GRAYSCALE)
    right = cv2.imread(str(folder / "right01.jpg"), cv2.IMREAD_GRAYSCALE)
    assert left is not None and right is not None, f"cannot read the stereo pair in {folder}"
    return left, right


def chessboard_centres(image):
    ok, corners = cv2.findChessboardCorners(image, (9, 6))
    assert ok, "the real chessboard image must show its 9x6 corners"
    return corners.reshape(-1, 2)[[0, 8, 45, 53, 22]]     # five well-spread real image points


def test_draw_detections_on_a_real_image(stereo_pair):
    left, _ = stereo_pair
    before = left.copy()
    centres = chessboard_centres(left)
    found = np.array([True, True, True, False, True])
    out = draw_detections(left, centres, found)
    assert np.array_equal(left, before), "the input image must not be modified"
    assert out.shape == left.shape + (3,)
    r = max(6, int(round(10 * left.shape[0] / 480)))
    for k, name in enumerate(EFFECTORS):
        ring = centres[k] + [r, 0]
        if found[k]:
            assert colour_near(out, ring, EFFECTOR_COLOURS[name], radius=2, tol=60), f"{name} ring missing"
        else:
            x, y = np.round(centres[k]).astype(int)
            assert np.array_equal(out[y - r: y + r, x - r: x + r, 0], left[y - r: y + r, x - r: x + r]), \
                "a marker not found must not be drawn"
    with pytest.raises(VideoInputError, match=r"centres must have shape \(5, 2\)"):
        draw_detections(left, centres[:4], found)


# --- MP4 ---------------------------------------------------------------------------------------

def read_video(path):
    cap = cv2.VideoCapture(str(path))
    assert cap.isOpened(), f"cv2 cannot open {path}"
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame)
    count = cap.get(cv2.CAP_PROP_FRAME_COUNT)
    cap.release()
    return frames, count


def test_skeleton_video_without_cameras(tmp_path):
    t, j = walk(30)
    info = write_skeleton_video(tmp_path / "out" / "skeleton.mp4", t, j, CHARACTER, view="side", height=240)
    assert info.codec == "mp4v" and (info.width, info.height) == (240, 240) and info.frames == 30
    assert abs(info.fps - 30.0) < 1e-6
    frames, count = read_video(info.path)
    assert len(frames) == 30 and count == 30
    assert frames[0].shape == (240, 240, 3)
    # The decoded frames are the rendered ones (up to compression) and the motion shows.
    assert np.abs(frames[0].astype(int) - frames[20].astype(int)).mean() > 0.3


def test_skeleton_video_beside_real_camera_views(tmp_path, stereo_pair):
    left, right = stereo_pair
    t, j = walk(24)
    marked = draw_detections(left, chessboard_centres(left), np.ones(5, bool))
    pairs = [(marked, right)] * 23 + [(None, right)]            # the last left image is missing
    info = write_skeleton_video(tmp_path / "beside.mp4", t, j, CHARACTER, camera_frames=pairs,
                                view="three_quarter", height=240)
    cam_w = int(round(left.shape[1] * 240 / left.shape[0]))
    assert (info.width, info.height) == (240 + 2 * cam_w, 240)
    frames, count = read_video(info.path)
    assert len(frames) == 24 and count == 24 and frames[0].shape == (240, info.width, 3)
    # The right panel holds the real image (grey) scaled to the panel.
    expected = cv2.resize(right, (cam_w, 240), interpolation=cv2.INTER_AREA).astype(int)
    panel = frames[0][:, 240 + cam_w + 2:, 1].astype(int)
    assert np.abs(panel[40:] - expected[40:, 2:]).mean() < 12
    with pytest.raises(VideoInputError, match="camera_frames ended after 3 pairs"):
        write_skeleton_video(tmp_path / "short.mp4", t, j, CHARACTER, camera_frames=pairs[:3], height=120)


def test_three_or_more_cameras_are_tiled_and_two_named_ones_are_the_pair(tmp_path, stereo_pair):
    """{camera: image} of three cameras: two rows of half-height tiles beside the figure (a blank one
    completes the grid); of two cameras left and right: the very video the (left, right) pairs give."""
    left, right = stereo_pair
    t, j = walk(6)
    views = [{"cam1": left, "cam2": right, "cam3": None}] * 6         # cam3 gave no image
    info = write_skeleton_video(tmp_path / "three.mp4", t, j, CHARACTER, camera_frames=views, height=240)
    tile_w = int(round(left.shape[1] * 120 / left.shape[0]))
    tile_w += tile_w % 2
    assert (info.width, info.height) == (240 + 2 * tile_w, 240)
    frames, _ = read_video(info.path)
    expected = cv2.resize(right, (tile_w, 120), interpolation=cv2.INTER_AREA).astype(int)
    cam2 = frames[0][:120, 240 + tile_w:, 1].astype(int)
    assert np.abs(cam2[30:, 2:] - expected[30:, 2:]).mean() < 12
    assert frames[0][120:, 240 + tile_w:].std() < 3.0                 # the blank fourth tile
    assert frames[0][195:, 240 + 4:240 + tile_w].std() < 3.0          # cam3's placeholder, below its text
    pair = write_skeleton_video(tmp_path / "pair.mp4", t, j, CHARACTER, camera_frames=[(left, right)] * 6, height=240)
    named = write_skeleton_video(tmp_path / "named.mp4", t, j, CHARACTER,
                                 camera_frames=[{"left": left, "right": right}] * 6, height=240)
    assert pair.path.read_bytes() == named.path.read_bytes()


def test_h264_video_and_bad_arguments(tmp_path):
    t, j = walk(12)
    info = write_skeleton_video(tmp_path / "web.mp4", t, j, CHARACTER, height=120, codec="h264", fps=25)
    frames, _ = read_video(info.path)
    assert info.codec == "h264" and len(frames) == 12 and frames[0].shape == (120, 120, 3)
    with pytest.raises(VideoInputError, match=r"\.mp4"):
        write_skeleton_video(tmp_path / "x.avi", t, j, CHARACTER)
    with pytest.raises(VideoInputError, match=r"times must have shape \(12,\)"):
        write_skeleton_video(tmp_path / "x.mp4", t[:5], j, CHARACTER)


# --- plots -------------------------------------------------------------------------------------

def assert_png(path, min_size=(600, 600)):
    data = path.read_bytes()
    assert data.startswith(b"\x89PNG\r\n\x1a\n"), f"{path} is not a PNG"
    img = cv2.imread(str(path))
    assert img is not None and img.shape[1] >= min_size[0] and img.shape[0] >= min_size[1]
    assert img.std() > 10, "the plot is blank"
    return img


def test_effector_and_joint_plots(tmp_path):
    rng = np.random.default_rng(3)
    t, j = walk(90)
    truth = forward_kinematics(j, CHARACTER)
    raw = truth + rng.normal(0, 0.01, truth.shape)
    raw_valid = np.ones((90, 5), bool)
    spikes = rng.choice(90, 6, replace=False)
    raw[spikes, 1] += 0.4
    raw_valid[spikes, 1] = False
    raw[7, 3] = np.nan                                   # a missed detection: a gap, not a rejection
    filtered = np.where(raw_valid[..., None], raw, np.nan)
    filtered_valid = raw_valid.copy()
    filtered_valid[[30, 31], :] = False
    p = plot_effector_curves(tmp_path / "effectors.png", t, raw, raw_valid, t, filtered, filtered_valid,
                             t, truth, truth=truth)
    assert_png(p)

    before = j + rng.normal(0, 1.5, j.shape)
    before[:, :3] = j[:, :3]
    before[:, 3] = ((before[:, 3] + 180 + 100) % 360) - 180   # wraps at ±180 inside the clip
    rejected = np.zeros((90, 15), bool)
    rejected[[5, 50], 5] = True
    q = plot_joint_curves(tmp_path / "joints.png", t, before, rejected, t[::2], j[::2])
    assert_png(q)

    with pytest.raises(PlotInputError, match=r"raw must have shape \(90, 5, 3\)"):
        plot_effector_curves(tmp_path / "bad.png", t, raw[:, :4], raw_valid, t, filtered, filtered_valid, t, truth)
    with pytest.raises(PlotInputError, match=r"rejected_mask must have shape"):
        plot_joint_curves(tmp_path / "bad.png", t, before, rejected[:, :3], t, j)


# --- report ------------------------------------------------------------------------------------

SUMMARY = {
    "title": "walk <07_03>",
    "frames_in": 416, "frames_out": np.int64(398),
    "scale": 0.97312,
    "stages": {"outliers": 14, "limb lengths": {"rejected": 4, "of": 402, "unit": "frames"},
               "joint limits": {"rejected": 7, "of": 4776, "unit": "angles", "note": "seed table relaxed"}},
    "accuracy": {"effector_rmse_mm": 11.234, "joint_rmse_deg": {"L_Elbow_Angle": 3.14159, "R_Knee_Angle": 2.5}},
    "graph": {"splines": {"knot_spacing_s": 0.1}},
}


def test_report_html_holds_the_numbers_and_links_the_plots(tmp_path):
    (tmp_path / "plots").mkdir()
    png = tmp_path / "plots" / "effectors.png"
    cv2.imwrite(str(png), np.full((20, 30, 3), 200, np.uint8))
    page = write_report(tmp_path / "report.html", SUMMARY, ["plots/effectors.png"])
    text = page.read_text()
    for needle in ("416", "398", "0.9731", "14", "4 of 402 (1.0%) frames", "7 of 4776 (0.1%) angles",
                   "seed table relaxed", "11.2", "3.14", "2.50", "End-effector RMSE (mm)", "Joint RMSE (deg)",
                   "graph.splines.knot_spacing_s", 'src="plots/effectors.png"'):
        assert needle in text, f"{needle!r} missing from the report"
    assert "walk &lt;07_03&gt;" in text and "<07_03>" not in text, "text must be HTML-escaped"
    assert not re.search(r"<script|https?://", text), "the page must be self-contained"
    embedded = write_report(tmp_path / "single.html", SUMMARY, ["plots/effectors.png"], embed_images=True)
    assert "data:image/png;base64," in embedded.read_text()
    with pytest.raises(ReportInputError, match="not found"):
        write_report(tmp_path / "r.html", SUMMARY, ["plots/missing.png"])
    with pytest.raises(ReportInputError, match="relative"):
        write_report(tmp_path / "r.html", SUMMARY, [str(png)])


def test_report_names_every_camera_with_its_figures(tmp_path):
    cameras = [{"camera": f"cam{i}", "frames": 120, "person": 118 - i, "seen": {"Head": 110 + i, "LeftHand": 100},
                "set_aside": {"Head": i, "LeftHand": 0}, "reprojection_px": [2.0 + i, 9.5]} for i in (1, 2, 3)]
    text = write_report(tmp_path / "r.html", dict(SUMMARY, cameras=cameras)).read_text()
    assert "Cameras: what each saw" in text
    for i in (1, 2, 3):
        assert f"<td>cam{i}</td>" in text and f"{117 - i + 1}" in text and f"{110 + i} ({i})" in text
        assert f"{2.0 + i:.1f} / 9.5" in text
    assert "cam3 : 120 frames, 115 with the person, 5.0 / 9.5 px" in format_summary_text(dict(SUMMARY, cameras=cameras))
    with pytest.raises(ReportInputError, match="cameras"):
        write_report(tmp_path / "bad.html", dict(SUMMARY, cameras=[{"frames": 3}]))


def test_summary_text_and_bad_fields():
    text = format_summary_text(SUMMARY)
    for needle in ("frames in / out : 416 / 398", "scale           : 0.9731", "outliers", "14",
                   "4 of 402 (1.0%) frames", "End-effector RMSE (mm): 11.2", "L_Elbow_Angle : 3.14"):
        assert needle in text, f"{needle!r} missing from:\n{text}"
    with pytest.raises(ReportInputError, match=r"summary\['frames_in'\] must be a non-negative integer"):
        format_summary_text({"frames_in": 3.5})
    with pytest.raises(ReportInputError, match=r"'stages'\]\['outliers'\]"):
        format_summary_text({"stages": {"outliers": "many"}})
    with pytest.raises(ReportInputError, match=r"'accuracy'\]\['joint_rmse_deg'\]"):
        format_summary_text({"accuracy": {"joint_rmse_deg": "small"}})
