"""N cameras through graphs/video.yaml (issue #26): the graph loader's `each:` expansion (one
pose_detector per camera), the take's pure parts (motion.capture.take: the frame join, the whole-take
triangulation over every view, the faults of three or more cameras), and on the renders of
../shared/data/render (skips without them): the two-camera graph's files unchanged by the
refactor and by `capture.videos`, four cameras nearer the truth than a pair, a camera whose video
ends early degrading the take to the cameras left."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from bus.graph import GraphError, load_graph
from tests.conftest import ROOT

GRAPH = ROOT / "graphs" / "video.yaml"
OUTPUTS = ("motion.bvh", "effectors.csv", "joints.csv", "flags.csv")


# ---- the graph ---------------------------------------------------------------------------------
def test_two_cameras_expand_to_the_pair_the_graph_always_had():
    g = load_graph(GRAPH)
    assert [n for n in g.nodes if n.startswith("pose_")] == ["pose_left", "pose_right"]
    assert {k: i.topic for k, i in g.nodes["triangulate"].inputs.items()} == \
        {"left": "pose_left/keypoints", "right": "pose_right/keypoints"}
    assert g.nodes["pose_left"].params["camera"] == "left"
    assert g.nodes["pose_right"].inputs["image"].topic == "capture/right"
    assert set(g.nodes["capture"].outputs) == {"left", "right", "preview_left", "preview_right", "preview"}
    assert list(g.nodes)[:4] == ["capture", "pose_left", "pose_right", "triangulate"]


def test_videos_expand_to_one_detector_per_camera_named_by_stem_or_cameras():
    videos = "[/v/cam1.mp4, /v/cam2.mp4, /v/cam3.mp4, /v/cam4.mp4]"
    g = load_graph(GRAPH, [f"capture.videos={videos}", "pose_cam3.min_visibility=0.6"])
    assert [n for n in g.nodes if n.startswith("pose_")] == [f"pose_cam{i}" for i in range(1, 5)]
    assert list(g.nodes["triangulate"].inputs) == ["cam1", "cam2", "cam3", "cam4"]
    assert g.nodes["pose_cam3"].params == {"camera": "cam3", "min_visibility": 0.6}
    assert set(g.nodes["capture"].outputs) == {"cam1", "cam2", "cam3", "cam4", "preview"} | \
        {f"preview_cam{i}" for i in range(1, 5)}
    assert [n for n in g.nodes["renderer"].inputs if n.startswith("view_")] == [f"view_cam{i}" for i in range(1, 5)]
    g = load_graph(GRAPH, ["capture.videos=[/v/a.mp4, /v/b.mp4, /v/c.mp4]", "capture.cameras=[cam2, cam3, cam1]"])
    assert list(g.nodes["triangulate"].inputs) == ["cam2", "cam3", "cam1"]
    assert g.nodes["pose_cam1"].inputs["image"].topic == "capture/cam1"


def test_check_names_a_bad_expansion():
    with pytest.raises(GraphError, match="repeat"):
        load_graph(GRAPH, ["capture.videos=[/a/cam1.mp4, /b/cam1.mp4]"])
    with pytest.raises(GraphError, match="must name each of the 3 videos"):
        load_graph(GRAPH, ["capture.videos=[/a/x.mp4, /b/y.mp4, /c/z.mp4]", "capture.cameras=[cam1, cam2]"])
    res = subprocess.run([sys.executable, "launch.py", str(GRAPH), "--check",
                          "--set", "capture.videos=[/v/cam1.mp4, /v/cam2.mp4, /v/cam3.mp4]"],
                         cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert "12 nodes" in res.stdout


def test_a_placeholder_without_each_is_named(tmp_path):
    text = GRAPH.read_text().replace("each: {camera: capture}", "")
    p = tmp_path / "g.yaml"
    p.write_text(text)
    with pytest.raises(GraphError, match=r"placeholder\(s\) \['camera'\]"):
        load_graph(p)


# ---- the take, pure ------------------------------------------------------------------------------
def _row(stamp=0.0):
    from motion.capture.pose import KEYPOINT_NAMES

    k = len(KEYPOINT_NAMES)
    return {"stamp": stamp, "px": np.zeros((5, 2)), "conf": np.ones(5, np.float32), "reason": np.zeros(5, np.uint8),
            "kpx": np.zeros((k, 2)), "kconf": np.ones(k, np.float32), "names": list(KEYPOINT_NAMES), "people": None}


def test_frame_join_goes_on_with_the_cameras_left_when_one_ends():
    from motion.capture.take import FrameJoin

    j = FrameJoin(("a", "b", "c"), max_pending=60)
    for i in range(3):
        for c in "abc":
            j.add(c, i, _row())
    assert [i for i, _ in j.ready()] == [0, 1, 2]
    j.add("a", 3, _row())
    j.add("b", 3, _row())
    assert j.ready() == []                     # c may still come
    j.end("c")
    out = j.ready()
    assert [(i, sorted(g)) for i, g in out] == [(3, ["a", "b"])]
    j.last_published = 3
    assert not j.add("c", 3, _row())           # late
    # a frame's rows come out in the cameras' order whichever camera's came first (the take's
    # numbers must not depend on which detector answered first)
    for c in "cab":
        j.add(c, 4, _row())
    assert [list(g) for _, g in j.ready()] == [["a", "b", "c"]]


def test_views_faults_name_the_camera_that_stopped():
    from motion.capture.take_faults import views_faults

    frames = list(range(10))
    views = [[""] * 10, [""] * 10, [""] * 6 + ["no frame"] * 4]
    assert views_faults(frames, views, ["a.mp4 (cam1)", "b.mp4 (cam2)", "c.mp4 (cam3)"]) == \
        ["c.mp4 (cam3): no frame in frames 6-9 (4 frames) while other cameras saw the person"]


def _render_take(clip, cameras):
    """The render's precomputed MediaPipe landmarks as the triangulate node's take [(frame, {camera: row})]."""
    from motion.capture.pose import _MP_INDEX, effectors_from_keypoints

    take = {}
    for c in cameras:
        lm = np.load(clip / "mediapipe" / f"{c}.npy")
        from motion.capture.multiview import load_camera_group

        cam = load_camera_group(clip / "calib.yaml").camera(c)
        for i in range(len(lm)):
            r = effectors_from_keypoints(lm[i, _MP_INDEX, :2], lm[i, _MP_INDEX, 3], cam.width, cam.height, 0.5)
            take.setdefault(i, {})[c] = {"stamp": i / 30, "px": r.effectors_px, "conf": r.effectors_conf,
                                         "reason": r.effectors_reason, "kpx": r.keypoints_px,
                                         "kconf": r.keypoints_conf, "names": list(r.keypoint_names), "people": None}
    return sorted(take.items())


def _take_error_mm(clip, cameras, **take_kw):
    from bench.cameras import POINTS, truth
    from motion.capture.multiview import load_camera_group
    from motion.capture.take import triangulate_take

    group = load_camera_group(clip / "calib.yaml").subset(cameras)
    t = triangulate_take(group, _render_take(clip, cameras), cameras, 15.0, 30.0, True, **take_kw)
    est = np.array([np.vstack([r.positions, b[0][:len(POINTS) - 5]]) for r, b in zip(t.results, t.body)])  # truth.csv's
    d = est - truth(clip)[:len(est)]
    e = 1000 * np.linalg.norm(d - np.nanmedian(d, axis=0), axis=-1)
    assert len(POINTS) == e.shape[1]
    return e, t


def test_every_view_of_the_walk_beats_its_best_pair(shared_data):
    clip = shared_data / "render" / "walk"
    four, t = _take_error_mm(clip, ("cam1", "cam2", "cam3", "cam4"))
    assert sum(r.set_aside.sum() for r in t.results) > 0      # views that disagreed were set aside
    pairs = [_take_error_mm(clip, p)[0] for p in (("cam1", "cam2"), ("cam1", "cam4"), ("cam3", "cam4"))]
    p95 = lambda e: np.nanpercentile(e, 95)                     # noqa: E731
    assert p95(four) < min(p95(e) for e in pairs)
    assert np.isfinite(four).mean() > max(np.isfinite(e).mean() for e in pairs)


def test_three_views_where_two_outvote_the_right_one_the_track_chooses(shared_data):
    """The walk's cam1+cam2+cam4 (MediaPipe's landmarks): where cam1 and cam4 put the left ankle off
    together and cam2 alone is right, the reprojection's set-aside leaves cam2 out and the ankle is
    0.25-0.4 m off (frames 3-12, 35-36, 110-112); its track tells, and the views it chooses are taken
    (the ankle's p95 257 -> 68 mm); the whole take better (pooled p95 103 -> 95 mm: the knee's choices
    in frames 7 and 35, next to an ankle the track could not place, are refused by their bones,
    pose._bones_refuse), its frames the same."""
    clip = shared_data / "render" / "walk"
    cams = ("cam1", "cam2", "cam4")
    before, _ = _take_error_mm(clip, cams, track_jump_m=None)
    after, t = _take_error_mm(clip, cams)
    # the frames whose views the track chose are said (the take's tally counts them for its status)
    from motion.capture.take import TakeTally, pose_frame
    from motion.capture.multiview import load_camera_group

    group = load_camera_group(clip / "calib.yaml").subset(cams)
    chosen = np.array([r.by_track if r.by_track is not None else np.zeros(5, bool) for r in t.results])
    tally = TakeTally(cams, False)
    for i, (r, b) in enumerate(zip(t.results, t.body)):
        tally.add(i, {c: None for c in cams}, pose_frame(group, {c: None for c in cams}, cams, 15.0, r, b))
    assert chosen[:, 3].sum() >= 3 and tally.stats(None)["chosen_by_track"]["LeftFoot"] == chosen[:, 3].sum()
    p95 = lambda e: np.nanpercentile(e, 95, axis=0)                                   # noqa: E731
    assert p95(before)[3] > 200 and p95(after)[3] < 100                               # LeftFoot
    assert np.nanpercentile(after[:, :13], 95) < np.nanpercentile(before[:, :13], 95) - 5
    assert np.nanmedian(after[:, :13]) <= np.nanmedian(before[:, :13]) + 0.5
    np.testing.assert_array_equal(np.isfinite(after), np.isfinite(before))


# ---- the graph on the renders --------------------------------------------------------------------
def _launch(args, timeout=600):
    res = subprocess.run([sys.executable, "launch.py", str(GRAPH), "--no-progress", "--quiet", *args],
                         cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    return res.returncode, res.stdout + res.stderr


def test_two_cameras_give_the_same_files_by_left_right_by_videos_and_from_their_detections(shared_data, tmp_path):
    """The same two videos through capture.left/right and through capture.videos, and the stages alone
    fed the first run's logged detections (launch --only, tools.bag play): the same four files, byte for byte."""
    from bench.faults import STAGES, run_stages

    clip = shared_data / "render" / "walk"
    cam1, cam2, calib = clip / "videos" / "cam1.mp4", clip / "videos" / "cam2.mp4", clip / "calib.yaml"
    common = ["--set", f"triangulate.calibration={calib}", "--set", "renderer.video=false"]
    log = tmp_path / "det.mcap"
    rc, text = _launch(["--set", f"capture.left={cam1}", "--set", f"capture.right={cam2}",
                        "--set", "triangulate.cameras=[cam1, cam2]", "--set", f"renderer.out_dir={tmp_path / 'pair'}",
                        *common, "--record", str(log), "--topics",
                        "pose_left/keypoints,pose_right/keypoints,capture/preview_left,capture/preview_right"])
    assert rc == 0, text
    rc, text = _launch(["--set", f"capture.videos=[{cam1}, {cam2}]", "--set", f"renderer.out_dir={tmp_path / 'videos'}",
                        *common])
    assert rc == 0, text
    assert "triangulate" in STAGES
    stages = run_stages("clean", log, calib, ("cam1", "cam2"), tmp_path / "stages")
    assert stages.returncode == 0, stages.log[-3000:]
    for name in OUTPUTS:
        first = (tmp_path / "pair" / name).read_bytes()
        assert first == (tmp_path / "videos" / name).read_bytes(), name
        assert first == (stages.out / name).read_bytes(), name


def test_a_video_that_ends_early_leaves_the_take_to_the_cameras_left(shared_data, tmp_path):
    from media.damage import write_damaged_copy

    clip = shared_data / "render" / "walk"
    short = tmp_path / "cam3.mp4"
    write_damaged_copy(clip / "videos" / "cam3.mp4", short, stop_after=60)
    videos = [clip / "videos" / "cam1.mp4", clip / "videos" / "cam2.mp4", short, clip / "videos" / "cam4.mp4"]
    out = tmp_path / "out"
    rc, text = _launch(["--set", f"capture.videos=[{', '.join(map(str, videos))}]",
                        "--set", f"triangulate.calibration={clip / 'calib.yaml'}", "--set", f"renderer.out_dir={out}",
                        "--set", "renderer.video=false"])
    assert rc == 3, text                                        # degraded, outputs written
    assert f"{short} (cam3 camera) stopped after frame 59; the take goes on with cam1, cam2, cam4" in text
    assert "cam3 camera): no frame in frames 60-119 (60 frames) while other cameras saw the person" in text
    rows = (out / "effectors.csv").read_text().splitlines()[1:]
    assert len(rows) == 120
    late = [r.split(",") for r in rows[60:]]
    assert sum(all(x != "" for x in r[1:]) for r in late) > 40   # the three cameras left still triangulate


def test_a_detector_that_dies_leaves_its_frames_to_the_cameras_left(shared_data, tmp_path):
    import os
    import signal

    from bus.harness import GraphProcess

    clip = shared_data / "render" / "walk"
    videos = ", ".join(str(clip / "videos" / f"cam{i}.mp4") for i in range(1, 5))
    out = tmp_path / "out"
    with GraphProcess(GRAPH, "--no-progress", "--set", f"capture.videos=[{videos}]",
                      "--set", f"triangulate.calibration={clip / 'calib.yaml'}", "--set", f"renderer.out_dir={out}",
                      "--set", "renderer.video=false", home=tmp_path / "home") as g:
        info = g.wait_announced()
        g.wait_until(lambda: g.sent("pose_cam3", "keypoints") >= 40, timeout_s=300)
        os.kill(info["nodes"]["pose_cam3"]["pid"], signal.SIGKILL)
        status = g.wait(600)
        text = g.output()
    assert status == 3, text[-3000:]
    assert "pose_cam3 died" in text
    fault = [line for line in text.splitlines() if "fault:" in line and "(cam3 camera): no frame in frames" in line]
    assert fault, text[-3000:]
    rows = (out / "effectors.csv").read_text().splitlines()[1:]
    assert len(rows) == 120
    assert sum(all(x != "" for x in r.split(",")[1:]) for r in rows[40:70]) > 20   # three cameras there


def test_a_sync_file_of_four_cameras_reads_the_videos_in_step(shared_data, tmp_path):
    """The render's unsync/ videos (cameras started 0-12 frames late) with a sync file of their offsets:
    read from the last camera's start on, the take's frame i is the scene's frame i + 12, and the four
    cameras triangulate it as the synchronous videos do (pooled p95 under 80 mm against the truth)."""
    import json

    from bench.cameras import errors_mm, logged_keypoints, score, truth

    clip = shared_data / "render" / "walk"
    late = json.loads((clip / "unsync" / "offsets.json").read_text())     # camera frame i = scene frame i + late
    sync = tmp_path / "sync.json"
    sync.write_text(json.dumps({"reference": "cam1", "offsets_s": {c: -n / 30 for c, n in late.items()}}))
    log = tmp_path / "kp.mcap"
    videos = ", ".join(str(clip / "unsync" / f"cam{i}.mp4") for i in range(1, 5))
    rc, text = _launch(["--set", f"capture.videos=[{videos}]", "--set", f"capture.sync={sync}",
                        "--set", f"triangulate.calibration={clip / 'calib.yaml'}",
                        "--set", f"renderer.out_dir={tmp_path / 'out'}", "--set", "renderer.video=false",
                        "--record", str(log), "--topics", "triangulate/keypoints"])
    assert rc in (0, 3), text
    kp = logged_keypoints(log)
    assert len(kp) == 120 - max(late.values())
    first = max(late.values())
    pooled = score(errors_mm({i + first: x for i, x in kp.items()}, truth(clip)))["pooled"]
    assert pooled[1] < 80.0, pooled


def test_sync_motion_over_three_unsynchronised_cameras(shared_data, tmp_path):
    """capture.sync=motion with three of the walk's unsync/ videos (cam1, cam2, cam3 started 0, 7 and 3
    frames late): every pair of cameras estimated over the whole videos (sync_warmup_s 4: over the
    first 3 s the walk's stride fits cam2 a second later as well, bench/RESULTS.md "Every camera"),
    the videos read in step from the latest start on (cam1 skips 7 frames, cam3 4), and the take
    triangulates the scene's frames i + 7 (pooled p95 under 80 mm against the truth)."""
    import json

    from bench.cameras import errors_mm, logged_keypoints, score, truth

    clip = shared_data / "render" / "walk"
    late = json.loads((clip / "unsync" / "offsets.json").read_text())     # camera frame i = scene frame i + late
    cams = ("cam1", "cam2", "cam3")
    log = tmp_path / "kp.mcap"
    videos = ", ".join(str(clip / "unsync" / f"{c}.mp4") for c in cams)
    res = subprocess.run([sys.executable, "launch.py", str(GRAPH), "--no-progress", "--set", f"capture.videos=[{videos}]",
                          "--set", "capture.sync=motion", "--set", "capture.sync_warmup_s=4",
                          "--set", f"triangulate.calibration={clip / 'calib.yaml'}",
                          "--set", f"renderer.out_dir={tmp_path / 'out'}", "--set", "renderer.video=false",
                          "--record", str(log), "--topics", "triangulate/keypoints"],
                         cwd=ROOT, capture_output=True, text=True, timeout=900)
    text = res.stdout + res.stderr
    assert res.returncode in (0, 3), text[-3000:]
    first = max(late[c] for c in cams)
    skipped = ", ".join(f"{c} {first - late[c]}" for c in cams)
    assert f"frames skipped at the start: {skipped}" in text, [ln for ln in text.splitlines() if "sync" in ln]
    assert "sync: 3 pairs of cameras checked" in text or "not checked" in text, text[-3000:]
    kp = logged_keypoints(log)
    assert len(kp) == 120 - first
    pooled = score(errors_mm({i + first: x for i, x in kp.items()}, truth(clip)))["pooled"]
    assert pooled[1] < 80.0, pooled


def test_three_cameras_each_a_tile_of_the_video_and_a_row_of_the_report(shared_data, tmp_path):
    """The walk's cameras 1-3 through graphs/video.yaml with the video: beside the 480 px figure, the
    three cameras' images tiled in two rows of 240 px (320 px wide each, the fourth tile blank), each
    tile its own camera's image (nearer its camera's frame than the other cameras'); report.html
    names each camera with its frames seen and reprojection error."""
    import cv2

    clip = shared_data / "render" / "walk"
    out = tmp_path / "out"
    cams = ("cam1", "cam2", "cam3")
    videos = ", ".join(str(clip / "videos" / f"{c}.mp4") for c in cams)
    rc, text = _launch(["--set", f"capture.videos=[{videos}]", "--set", f"triangulate.calibration={clip / 'calib.yaml'}",
                        "--set", f"renderer.out_dir={out}"])
    assert rc in (0, 3), text[-3000:]
    times = [float(r.split(",")[0]) for r in (out / "joints.csv").read_text().splitlines()[1:]]
    cap = cv2.VideoCapture(str(out / "video.mp4"))
    assert (cap.get(cv2.CAP_PROP_FRAME_WIDTH), cap.get(cv2.CAP_PROP_FRAME_HEIGHT)) == (480 + 2 * 320, 480)
    k = len(times) // 2
    cap.set(cv2.CAP_PROP_POS_FRAMES, k)
    ok, frame = cap.read()
    cap.release()
    assert ok
    sources = []
    for c in cams:
        src = cv2.VideoCapture(str(clip / "videos" / f"{c}.mp4"))
        src.set(cv2.CAP_PROP_POS_FRAMES, round(times[k] * 30))
        ok, img = src.read()
        src.release()
        sources.append(cv2.resize(img, (320, 240), interpolation=cv2.INTER_AREA).astype(float))
    tiles = [frame[r:r + 240, x:x + 320].astype(float) for r, x in ((0, 480), (0, 800), (240, 480), (240, 800))]
    for i, tile in enumerate(tiles[:3]):
        inner = (slice(30, None), slice(4, None))      # below the camera's name, right of the seam
        diff = [np.abs(tile[inner] - s[inner]).mean() for s in sources]
        assert int(np.argmin(diff)) == i and diff[i] < 12.0, (i, diff)
    assert tiles[3].std() < 3.0                         # the blank fourth tile
    report = (out / "report.html").read_text()
    assert "Cameras: what each saw" in report
    for c in cams:
        row = report.split(f"<td>{c}</td>", 1)[1].split("</tr>", 1)[0]
        cells = [x.split("</td>")[0] for x in row.split('<td class="num">')[1:]]
        assert int(cells[0]) == len(times) and int(cells[1]) > 0.9 * len(times), (c, cells)
        median, p95 = map(float, cells[-1].split(" / "))
        assert 0 < median < 15.0 and median <= p95, (c, cells)


def test_three_cameras_logged_and_replayed_give_the_same_files(shared_data, tmp_path):
    """The MCAP log of a three-camera run (each camera's detections and preview on its own topic) fed
    to the stages alone (launch --only, tools.bag play): the graph's own four files byte for byte
    (the IK's last bits once varied with the heap: tests/test_full_body.py's same-bits test), and the
    video with every camera's tile."""
    import os

    import cv2

    from bench.faults import STAGES
    from bus.harness import GraphProcess
    from bus.record import read_log

    clip = shared_data / "render" / "walk"
    cams = ("cam1", "cam2", "cam3")
    videos = ", ".join(str(clip / "videos" / f"{c}.mp4") for c in cams)
    common = ["--set", f"capture.videos=[{videos}]", "--set", f"triangulate.calibration={clip / 'calib.yaml'}"]
    log = tmp_path / "det.mcap"
    topics = [f"pose_{c}/keypoints" for c in cams] + [f"capture/preview_{c}" for c in cams]
    rc, text = _launch([*common, "--set", f"renderer.out_dir={tmp_path / 'run'}", "--set", "renderer.video=false",
                        "--record", str(log), "--topics", ",".join(topics)])
    assert rc == 0, text[-3000:]
    logged = {}
    for m in read_log(str(log), set(topics)):
        logged[m.topic] = logged.get(m.topic, 0) + 1
    assert sorted(logged) == sorted(topics) and all(n >= 120 for n in logged.values()), logged
    out, home = tmp_path / "stages", tmp_path / "home"
    with GraphProcess(GRAPH, "--no-progress", *common, "--set", f"renderer.out_dir={out}", "--only", ",".join(STAGES),
                      home=home) as g:
        g.wait_announced()
        play = subprocess.run([sys.executable, "-m", "tools.bag", "play", str(log), "--speed", "1"], cwd=ROOT,
                              capture_output=True, text=True, timeout=600, env=dict(os.environ, MOCAP_HOME=str(home)))
        assert play.returncode == 0, play.stderr[-2000:]
        assert g.wait(600) == 0, g.output()[-3000:]
    for name in OUTPUTS:
        assert (tmp_path / "run" / name).read_bytes() == (out / name).read_bytes(), name
    cap = cv2.VideoCapture(str(out / "video.mp4"))
    assert (cap.get(cv2.CAP_PROP_FRAME_WIDTH), cap.get(cv2.CAP_PROP_FRAME_HEIGHT)) == (480 + 2 * 320, 480)
    cap.release()


def test_a_view_that_disagrees_is_set_aside_for_that_effector_alone(shared_data):
    """Three views of the walk's true effectors (projected by its calibration), the third's left hand
    40 px off: triangulated from the other two (set aside there, flagged in set_aside), the rest from all three."""
    from bench.cameras import truth
    from motion.capture.multiview import load_camera_group
    from motion.capture.pose import KEYPOINT_NAMES
    from motion.capture.take import triangulate_views

    clip = shared_data / "render" / "walk"
    group = load_camera_group(clip / "calib.yaml").subset(["cam1", "cam2", "cam3"])
    true = truth(clip)[30, :5]
    px = group.project(true)                                  # (3, 5, 2)
    px[2, 1] += (40.0, 0.0)
    k = len(KEYPOINT_NAMES)
    r = triangulate_views(group, px, np.ones((3, 5)), np.zeros((3, 5), np.uint8), np.full((3, k, 2), np.nan),
                          np.zeros((3, k)), np.zeros((3, 2), bool), 15.0, 30.0)
    assert r.valid.all()
    assert np.abs(r.positions - true).max() < 1e-6
    assert r.set_aside.tolist() == [[False] * 5, [False] * 5, [False, True, False, False, False]]
    # a hand seen by one view alone: not triangulated, why said as the pair's status
    reason = np.zeros((3, 5), np.uint8)
    reason[1:, 2] = 2
    r = triangulate_views(group, px, np.ones((3, 5)), reason, np.full((3, k, 2), np.nan), np.zeros((3, k)),
                          np.zeros((3, 2), bool), 15.0, 30.0)
    assert not r.valid[2] and r.status[2] != 0 and np.isnan(r.positions[2]).all()


def test_live_triangulation_of_four_cameras(shared_data, tmp_path):
    """triangulate's live form (a trailing left/right window, the bones held after their first frames:
    motion.capture.take.LiveViewsTriangulation) over the walk's four cameras."""
    from bench.cameras import errors_mm, logged_keypoints, score, truth

    clip = shared_data / "render" / "walk"
    log = tmp_path / "kp.mcap"
    videos = ", ".join(str(clip / "videos" / f"cam{i}.mp4") for i in range(1, 5))
    rc, text = _launch(["--set", f"capture.videos=[{videos}]", "--set", "triangulate.left_right_window=30",
                        "--set", f"triangulate.calibration={clip / 'calib.yaml'}",
                        "--set", f"renderer.out_dir={tmp_path / 'out'}", "--set", "renderer.video=false",
                        "--record", str(log), "--topics", "triangulate/keypoints"])
    assert rc in (0, 3), text
    pooled = score(errors_mm(logged_keypoints(log), truth(clip)))["pooled"]
    assert pooled[0] < 30.0 and pooled[1] < 80.0 and pooled[2] > 0.8 * 120 * 12, pooled


def test_live_capture_of_three_devices_publishes_each_camera(shared_data, tmp_path):
    """graphs/live_pose.yaml with capture.devices (three video files stand in for the devices: OpenCV
    opens either): one detector per camera, each camera's frames on its own output, one index each."""
    clip = shared_data / "render" / "walk"
    devices = ", ".join(str(clip / "videos" / f"cam{i}.mp4") for i in range(1, 4))
    g = load_graph(ROOT / "graphs" / "live_pose.yaml", [f"capture.devices=[{devices}]"])
    assert [n for n in g.nodes if n.startswith("pose_")] == ["pose_cam1", "pose_cam2", "pose_cam3"]
    assert g.nodes["pose_cam2"].inputs["image"].mode == "latest"
    res = subprocess.run([sys.executable, "launch.py", str(ROOT / "graphs" / "live_pose.yaml"), "--no-progress",
                          "--set", f"capture.devices=[{devices}]", "--set", "capture.max_frames=30",
                          "--set", f"triangulate.calibration={clip / 'calib.yaml'}",
                          "--set", f"renderer.out_dir={tmp_path / 'out'}", "--set", "renderer.video=false"],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    text = res.stdout + res.stderr
    done = next(line for line in text.splitlines() if line.startswith("[capture] INFO done:"))
    for cam in ("cam1", "cam2", "cam3"):
        assert f"out capture/{cam}: sent 30" in done, done
    assert "[triangulate] INFO done:" in text and "in cam3 (pose_cam3/keypoints): received" in text


def test_the_hands_whose_views_the_forearm_chose_are_counted(shared_data):
    """The dance's four cameras (MediaPipe's landmarks): the frames where a hand's views were chosen
    again by its forearm (motion.capture.take.effectors_by_bone) are said per frame (by_bone) and the
    take's tally counts them for its status (chosen_by_forearm); without hand_bones none is."""
    from motion.capture.multiview import load_camera_group
    from motion.capture.take import TakeTally, pose_frame

    clip = shared_data / "render" / "dance"
    cams = ("cam1", "cam2", "cam3", "cam4")
    group = load_camera_group(clip / "calib.yaml").subset(cams)

    def tallied(**kw):
        _, t = _take_error_mm(clip, cams, **kw)
        chosen = np.array([r.by_bone if r.by_bone is not None else np.zeros(5, bool) for r in t.results])
        tally = TakeTally(cams, False)
        for i, (r, b) in enumerate(zip(t.results, t.body)):
            tally.add(i, {c: None for c in cams}, pose_frame(group, {c: None for c in cams}, cams, 15.0, r, b))
        return chosen, tally.stats(None)["chosen_by_forearm"]

    chosen, said = tallied()
    assert chosen[:, 1:3].sum() >= 1 and not chosen[:, [0, 3, 4]].any()           # the hands only
    assert said == {"LeftHand": int(chosen[:, 1].sum()), "RightHand": int(chosen[:, 2].sum())}
    chosen, said = tallied(hand_bones=False)
    assert not chosen.any() and said == {"LeftHand": 0, "RightHand": 0}
