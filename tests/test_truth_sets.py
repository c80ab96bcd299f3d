"""bench/truth.py on sets of 3 and 4 cameras (issue #26): each set against the best of its pairs, the
targets, the section; and the CLI's set scoring through the graph's stages on the rendered walk's three
cameras, fed the clip's precomputed MediaPipe landmarks (../shared/data/render, skipped where absent;
loose bounds)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from bench import truth as T

POINTS = T.POINTS


def row(clip, cams, median, p95, angles=3.0):
    """A made-up full-body row: every point's BVH median / p95 after the offset (a number, or {point: number})."""
    def at(v, p):
        return v[p] if isinstance(v, dict) else v
    bvh = {p: {"median": at(median, p) + 5, "p95": at(p95, p) + 5, "median_offset": at(median, p),
               "p95_offset": at(p95, p), "given": 1.0} for p in POINTS}
    return {"clip": clip, "pair": list(cams), "graph": "video", "budget": {k: bvh for k in ("bvh", "plain DLT", "triangulate", "lengths", "spline")},
            "angles": {a: angles for a in T.ANGLES}, "angles_dlt": {a: angles for a in T.ANGLES},
            "bones": {"thigh": 0.01}, "coverage": {p: 1.0 for p in POINTS}, "pooled": {},
            "detector": {c: {"median_px": 3.0} for c in cams}, "detector_both_views": {p: 1.0 for p in POINTS}}


PAIRS = [row("walk", ("cam1", "cam2"), 30, 100), row("walk", ("cam1", "cam3"), 60, 300),
         row("walk", ("cam2", "cam3"), {**{p: 25 for p in POINTS}, "RightHand": 40}, 90)]


def test_a_set_better_than_each_of_its_pairs_at_every_joint():
    s = row("walk", ("cam1", "cam2", "cam3"), 20, 80)
    vs = T.versus_pairs(s, T.pair_rows(PAIRS))
    assert vs["pairs_missing"] == []
    assert all(v["better"] for v in vs["points"].values())
    # the best is taken per joint and per statistic: the median's from cam2+cam3, the hand's from cam1+cam2
    assert vs["points"]["Head"]["best_median"] == 25 and vs["points"]["Head"]["best_median_pair"] == "cam2+cam3"
    assert vs["points"]["RightHand"]["best_median"] == 30 and vs["points"]["RightHand"]["best_median_pair"] == "cam1+cam2"
    assert vs["points"]["Head"]["best_p95"] == 90
    assert T.set_targets(s, vs)["vs best pair"]


def test_one_joint_no_better_than_its_best_pair_misses_the_target():
    # the left knee's median below every pair's, its p95 not below cam2+cam3's 90
    s = row("walk", ("cam1", "cam2", "cam3"), 20, {**{p: 80 for p in POINTS}, "LeftKnee": 90})
    vs = T.versus_pairs(s, T.pair_rows(PAIRS))
    assert [p for p, v in vs["points"].items() if not v["better"]] == ["LeftKnee"]
    assert not T.set_targets(s, vs)["vs best pair"]


def test_missing_pairs_are_named_and_the_target_not_met():
    s = row("walk", ("cam1", "cam2", "cam4"), 10, 20)
    vs = T.versus_pairs(s, T.pair_rows(PAIRS))
    assert vs["pairs_missing"] == ["cam1+cam4", "cam2+cam4"]
    assert not T.set_targets(s, vs)["vs best pair"]
    assert T.versus_pairs(row("dance", ("cam1", "cam2", "cam3"), 10, 20), T.pair_rows(PAIRS)) is None


def test_the_four_camera_targets():
    good = row("walk", ("cam1", "cam2", "cam3", "cam4"), 20, 60, angles=4.0)
    assert {k for k, v in T.set_targets(good, None).items() if v} == {"median", "p95", "angles"}
    bad = row("walk", ("cam1", "cam2", "cam3", "cam4"), {**{p: 20 for p in POINTS}, "LeftHand": 21}, 61, angles=4.0)
    bad["angles"]["elbow flexion"] = 6.0
    assert not any(T.set_targets(bad, None).values())


def test_the_sets_section_marks_the_joints_not_better_and_counts_the_targets():
    sets = [row("walk", ("cam1", "cam2", "cam3"), 20, {**{p: 80 for p in POINTS}, "LeftKnee": 90}),
            row("walk", ("cam1", "cam2", "cam3", "cam4"), 15, 50, angles=3.5)]
    meta = {"when": "2026-12-24 19:40", "machine": "test", "seconds": 1.0, "command": "python bench/truth.py --cameras 3,4"}
    text = T.format_sets_section({"rows": sets}, meta, {"rows": PAIRS}, "made-up pairs")
    assert text.startswith(f"## {T.SETS_SECTION}\n") and "made-up pairs" in text
    vs_line = [ln for ln in text.splitlines() if ln.startswith("| walk | cam1+cam2+cam3 |") and "12 of 13" in ln]
    assert len(vs_line) == 1 and "**20 / 90 (25 / 90)**" in vs_line[0]
    targets = text.split("### Targets (issue #26)")[1]
    # all four: median, p95 and angles met; its pairs with cam4 missing, so not shown better than them
    assert "| every joint's median <= 20 mm after the offset | 4 cameras | 1 of 1 | – |" in targets
    assert "| better than the best pair at every joint | 4 cameras | 0 of 1 | walk cam1+cam2+cam3+cam4 (pair cam1+cam4 missing, pair cam2+cam4 missing, pair cam3+cam4 missing) |" in targets
    assert "| better than the best pair at every joint | 3 cameras | 0 of 1 | walk cam1+cam2+cam3 (LeftKnee) |" in targets


def test_camera_sets_of_the_render(shared_data):
    from motion.capture.multiview import load_camera_group

    group = load_camera_group(shared_data / "render" / "walk" / "calib.yaml")
    threes = T.camera_sets(group, 3)
    assert [s["pair"] for s in threes] == [("cam1", "cam2", "cam3"), ("cam1", "cam2", "cam4"),
                                          ("cam1", "cam3", "cam4"), ("cam2", "cam3", "cam4")]
    assert threes[0]["pairs"] == [["cam1", "cam2"], ["cam1", "cam3"], ["cam2", "cam3"]]
    assert [s["pair"] for s in T.camera_sets(group, 4)] == [("cam1", "cam2", "cam3", "cam4")]
    assert T.camera_sets(group, 2) == T.camera_pairs(group)
    with pytest.raises(ValueError, match="the clip has 4 cameras"):
        T.camera_sets(group, 5)


def precomputed_detections(clip_dir, cameras, out):
    """A log of what the cameras' pose_detector processes publish (pose_{camera}/keypoints, one frame each
    at 30 fps, and their ends), made of the clip's precomputed MediaPipe landmarks (mediapipe/camK.npy)."""
    from bench.renders import render_keypoints
    from bus.record import McapLog
    from motion.capture.multiview import load_camera_group
    from motion.capture.pose import effectors_from_keypoints
    from msgs import EndOfStream
    from nodes.pose_detector import keypoints_message

    group = load_camera_group(clip_dir / "calib.yaml", list(cameras))
    w = McapLog(str(out))
    t0 = 1_000_000_000
    try:
        tracks = [render_keypoints(clip_dir.name, c, root=clip_dir.parent) for c in cameras]
        frames = min(len(px) for px, _ in tracks)
        for i in range(frames):
            for cam, topic, (px, conf) in zip(group.cameras, T.detection_topics(cameras), tracks):
                res = effectors_from_keypoints(px[i], conf[i], cam.width, cam.height, 0.0)
                msg = keypoints_message(res, i / T.FPS, i, cam.name, f"{cam.name}.mp4", cam.width, cam.height)
                w.write(topic, msg, t0 + int(i / T.FPS * 1e9))
        end = t0 + int(frames / T.FPS * 1e9)
        for topic in T.detection_topics(cameras):
            w.write(topic, EndOfStream(last_seq=frames - 1, reason="done"), end)
    finally:
        w.close()
    return out


def test_three_cameras_scored_through_the_stages(shared_data, tmp_path, capsys):
    clip = shared_data / "render" / "walk"
    if not (clip / "truth.csv").exists() or not (clip / "mediapipe" / "cam1.npy").exists():
        pytest.skip(f"the rendered walk with its precomputed landmarks is not at {clip}")
    cams = ("cam1", "cam2", "cam3")
    earlier = tmp_path / "earlier"
    earlier.mkdir()
    precomputed_detections(clip, cams, earlier / "walk_cam1_cam2_cam3_video.mcap")
    pairs = tmp_path / "pairs.json"
    pairs.write_text(json.dumps({"rows": PAIRS, "meta": {"when": "made up"}}))
    scores = tmp_path / "sets.json"
    assert T.main(["--clips", "walk", "--cameras", "3", "--pairs", "cam1+cam2+cam3", "--graphs", "video",
                   "--detections", str(earlier), "--work", str(tmp_path / "work"), "--json", str(scores),
                   "--pairs-json", str(pairs)]) == 0
    r = json.loads(scores.read_text())
    assert [x["pair"] for x in r["rows"]] == [list(cams)]
    assert [s["pair"] for s in r["sets"]["walk"]][0] == list(cams)
    x = r["rows"][0]
    assert x["status"] == 0 and x["frames_out"] == 120
    assert set(x["detector"]) == set(cams)
    b = x["budget"]["bvh"]
    # loose: far from what three cameras give (worst median about 30 mm, p95 about 90 mm after the offset)
    for p in POINTS:
        assert b[p]["median_offset"] <= 60.0, (p, b[p])
        assert b[p]["p95_offset"] <= 260.0, (p, b[p])
        assert b[p]["given"] == 1.0, p
    assert x["angles"]["trunk lean"] < 8.0, x["angles"]
    out = capsys.readouterr().out
    assert f"## {T.SETS_SECTION}" in out and f"## {T.SECTION}\n" not in out
    assert "pairs.json's pairs (made up)" in out


def test_nothing_matched_is_an_error(shared_data, tmp_path, capsys):
    if not (shared_data / "render" / "walk" / "truth.csv").exists():
        pytest.skip("the rendered walk is not in ../shared/data/render")
    # a pair's name with --cameras 3 names no set: nothing runs, and the run says so
    assert T.main(["--clips", "walk", "--cameras", "3", "--pairs", "cam1+cam2", "--graphs", "video",
                   "--work", str(tmp_path)]) == 2
    assert "nothing scored" in capsys.readouterr().err
