"""Faults injected into the Pose2Sim demo (issue #17), each through graphs/video.yaml as a user runs
it (bench/faults.py makes the damaged copies with OpenCV, media.damage, and runs them): the frames
that could be had become a BVH, the fault is named in the report (summary.json's faults) and the
log with its file, camera and frames, and the exit status tells a degraded take (3) from a
complete one (0); a calibration for other cameras stops the run (exit 2) with nothing written.
cam01 + cam02; skips without ../shared/data/pose2sim_demo."""
from __future__ import annotations

from collections import Counter

import json
import re

import pytest

from bench.faults import KILL_AFTER, fault, named_frames, run_take


@pytest.fixture(scope="module")
def demo(shared_data, tmp_path_factory):
    from tests.demo_data import demo_cameras, demo_dir

    d = demo_dir(shared_data)
    work = tmp_path_factory.mktemp("faults")
    calib = work / "calib.yaml"
    demo_cameras(shared_data).save(calib)          # all four cameras; each run picks its pair by name
    return d / "videos", calib, work


def _take(demo, name):
    videos, calib, work = demo
    run = run_take(fault(name), videos, calib, ("cam01", "cam02"), work)
    summary = json.loads((run.out / "summary.json").read_text()) if (run.out / "summary.json").exists() else None
    return run, summary


def _bvh_frames(run) -> int:
    return int(re.search(r"Frames:\s*(\d+)", (run.out / "motion.bvh").read_text()).group(1))


def _flags(run) -> list[list[str]]:
    return [row.split(",")[1:] for row in (run.out / "flags.csv").read_text().splitlines()[1:]]


def _named(summary, log, *words, frames=()):
    """The fault named in summary.json and in the log: a message with every word and the frames."""
    hits = [t for t in summary["faults"] if all(w in t for w in words) and set(frames) <= named_frames(t)]
    assert hits, summary["faults"]
    assert all(h.split(": ", 1)[1] in log for h in hits), log[-3000:]
    assert "[supervisor] faults (a degraded take" in log
    return hits


@pytest.mark.parametrize("name, frames", [("frames dropped", range(30, 36)), ("corrupt frame", [50])])
def test_frames_one_camera_lost_are_named_flagged_and_the_take_goes_on(demo, name, frames):
    run, summary = _take(demo, name)
    assert run.returncode == 3, run.log[-4000:]
    assert _bvh_frames(run) == 100 and summary["frames_out"] == 100
    _named(summary, run.log, str(run.right), "right camera", "no person", frames=frames)
    flags = _flags(run)
    assert all(flags[i] == ["missing"] * 5 for i in frames), [flags[i] for i in frames]
    assert "outputs written to" in run.log


def test_a_camera_that_stops_gives_the_frames_before_it(demo):
    run, summary = _take(demo, "camera stops")
    assert run.returncode == 3, run.log[-4000:]
    assert _bvh_frames(run) == 60 and summary["frames_out"] == 60
    _named(summary, run.log, str(run.right), "right camera", "stopped after frame 59", str(run.left),
           frames=range(60, 100))


def test_a_person_leaving_and_coming_back(demo):
    run, summary = _take(demo, "person leaves")
    assert run.returncode == 3, run.log[-4000:]
    assert _bvh_frames(run) == 100
    _named(summary, run.log, "no person in either camera", str(run.left), str(run.right), frames=range(40, 60))
    flags = _flags(run)
    assert all(flags[i] == ["missing"] * 5 for i in range(40, 60))
    # the head seen before and after (flags.csv's words for a point seen: ok; held, the trunk beside the
    # gap not solved; joint_limit, the neck outside its limits: 11 frames here)
    head = Counter(r[0] for r in flags[:40] + flags[60:])
    assert head["ok"] + head["held"] + head["joint_limit"] >= 70, head


def test_a_detector_killed_mid_take_is_respawned_and_its_gap_named(demo):
    run, summary = _take(demo, "detector killed")
    assert run.returncode == 3, run.log[-4000:]
    assert "[supervisor] pose_right died (signal SIGKILL); respawning" in run.log
    assert any("pose_right died (signal SIGKILL) and was respawned" in t for t in summary["faults"]), summary
    assert _bvh_frames(run) == 100 and summary["frames_out"] == 100
    # the frames lost while it was down (if any) are named by camera and frame, after the kill
    gaps = [t for t in summary["faults"] if "right camera): no frame in frame" in t]
    for t in gaps:
        assert str(run.right) in t and min(named_frames(t)) >= KILL_AFTER - 10, t
    lost = sum(len(named_frames(t)) for t in gaps)
    flags = _flags(run)
    assert sum(r == ["missing"] * 5 for r in flags) >= lost


def test_a_calibration_for_other_cameras_stops_the_run_and_writes_nothing(demo):
    run, summary = _take(demo, "other calibration")
    assert run.returncode == 2, run.log[-4000:]
    line = [ln for ln in run.log.splitlines() if "[triangulate] ERROR" in ln]
    assert len(line) == 1, run.log[-4000:]
    # whichever camera's first frame comes first: cam01's video for cam03, or cam02's for cam04
    assert any(f"{video}, frame 0 ({side} camera, calibrated as {cam}): the image is 1080x1920 px but" in line[0]
               and f"calibrated for {cam} at 1088x1920 px" in line[0]
               for video, side, cam in ((run.left, "left", "cam03"), (run.right, "right", "cam04"))), line
    assert "stopping the graph (a configuration error)" in run.log
    assert summary is None and not (run.out / "motion.bvh").exists() and not (run.out / "joints.csv").exists()
    assert "outputs written to" not in run.log


def test_a_calibration_of_other_cameras_of_the_same_size_triangulates_nothing(demo):
    """cam02 + cam04 filmed, cam01 + cam03 calibrated (the same image sizes): 86 % of the effectors both
    cameras see are off the epipolar line (1-13 % with the right calibration), so nothing is published,
    one line says why, exit 1, no file written."""
    videos, calib, work = demo
    run = run_take(fault("other calibration"), videos, calib, ("cam02", "cam04"), work)
    assert run.returncode == 1, run.log[-4000:]
    line = [ln for ln in run.log.splitlines() if "[triangulate] ERROR" in ln]
    assert len(line) == 1 and f"{run.left} (left camera) and {run.right} (right camera) do not fit {calib} " \
        "(cam01 and cam03)" in line[0] and "off the epipolar line" in line[0], line
    assert not (run.out / "motion.bvh").exists() and "outputs written to" not in run.log


def test_the_clean_take_is_complete(demo):
    run, summary = _take(demo, "clean")
    assert run.returncode == 0, run.log[-4000:]
    assert summary["faults"] == [] and _bvh_frames(run) == 100
    assert set(summary["actor_fields"].values()) == {"measured"}


def test_view_faults_name_each_camera_s_runs_and_the_frames_neither_saw():
    """motion.capture.take_faults on its own (no demo needed)."""
    from motion.capture.take_faults import commonest_reasons, frame_runs, view_faults

    frames = list(range(10)) + list(range(12, 20))           # frames 10-11 never reached triangulate
    left = [""] * 18
    right = [""] * 18
    for i in (2, 3, 4):
        right[i] = "no person"
    right[7] = "no frame"
    for i in (14, 15):                                        # frames 16-17
        left[i] = right[i] = "no person"
    assert frame_runs(frames, [r != "" for r in right]) == [(2, 4), (7, 7), (16, 17)]
    got = view_faults(frames, left, right, ("a.mp4 (left camera)", "b.mp4 (right camera)"))
    assert got == ["no person in either camera, a.mp4 (left camera) and b.mp4 (right camera), in frames 16-17 "
                   "(2 frames) (the person left the view, or both cameras lost them)",
                   "b.mp4 (right camera): no person in frames 2-4 (3 frames) while the other camera saw the person",
                   "b.mp4 (right camera): no frame in frame 7 (1 frame) while the other camera saw the person"]
    assert view_faults(frames, [""] * 18, [""] * 18) == []
    assert view_faults([0, 1], ["no person"] * 2, ["no person"] * 2) == []     # nobody ever: not a fault, nothing
    assert commonest_reasons({"right: no person": 60, "ok": 0, "off epipolar line": 3}) == \
        "right: no person 60, off epipolar line 3"


def _whole_take_fails():
    """The triangulate node whose whole-take step (the left/right decision and bone lengths over the
    take) fails as a singular fit does, before any frame is out (the node process imports it by name:
    tests.test_faults:TriangulateWholeTakeFails)."""
    import numpy as np

    from motion.capture.take_stream import PoseTakeStream
    from nodes.triangulate import Triangulate

    class WholeTakeFails(PoseTakeStream):
        def _whole_take(self):
            self.take = None
            raise np.linalg.LinAlgError("SVD did not converge")
            yield       # a generator, as the step it stands for

    class TriangulateWholeTakeFails(Triangulate):
        def setup(self) -> None:
            super().setup()
            self.take = WholeTakeFails(self.cameras, self.p)

    return TriangulateWholeTakeFails


TriangulateWholeTakeFails = _whole_take_fails()


def test_triangulate_falls_back_to_frame_by_frame_when_the_whole_take_fails_and_says_so(shared_data, tmp_path):
    """Offline stages that cannot do their whole-clip work fall back to their frame-by-frame form and
    say so (issue #17): cam01 + cam02's MediaPipe keypoints of the demo's 100 frames into triangulate
    (graphs/video.yaml's parameters) whose whole-take step raises. Every frame comes out, triangulated
    by the live form about as often as the whole take triangulates them, and the fault names why."""
    import numpy as np

    from bus.graph import load_graph
    from bus.harness import feed_edge, run_isolated
    from tests.demo_data import demo_cameras, demo_tracks
    from tests.test_whole_body_edges import GRAPH, camera_messages

    tracks = demo_tracks(shared_data)
    calib = tmp_path / "calib.yaml"
    demo_cameras(shared_data).save(calib)
    params = {"calibration": str(calib), "cameras": ["cam01", "cam02"]}
    messages = {"left": camera_messages(tracks["cam01"], "left"), "right": camera_messages(tracks["cam02"], "right")}
    whole = feed_edge(GRAPH, "triangulate", messages, params=params, timeout_s=180)
    assert whole.returncode == 0, whole.log[-3000:]
    node = load_graph(GRAPH).nodes["triangulate"]
    topics = {i: s.topic for i, s in node.inputs.items()}
    feed = [(topics[side], m) for side in ("left", "right") for m in messages[side]]
    run = run_isolated("tests.test_faults:TriangulateWholeTakeFails", "triangulate", {**node.params, **params},
                       feed, topics, timeout_s=180)
    assert run.returncode == 0, run.log[-3000:]
    assert "fault: the whole-take left/right decision and bone lengths failed (LinAlgError: SVD did not " \
           "converge); the 100 frames are triangulated frame by frame instead" in run.log, run.log[-3000:]
    for out in ("effectors", "keypoints"):
        assert sum(len(m.stamps) for m in run.outputs[out]) == 100
    stamps = np.concatenate([m.stamps for m in run.outputs["effectors"]])
    np.testing.assert_allclose(stamps, np.arange(100) / 60.0)
    valid = np.concatenate([m.valid for m in run.outputs["effectors"]]).sum(axis=0)
    valid_whole = np.concatenate([m.valid for m in whole.outputs["effectors"]]).sum(axis=0)
    assert (valid >= 0.8 * valid_whole).all() and valid.sum() > 300, (valid, valid_whole)


def test_faulted_detections_take_the_faults_frames_from_a_logged_take(tmp_path):
    """bench/faults.py's stages-alone runs: a logged take's detections with a fault done to them —
    the damaged frames of the faulted camera without a person, the frames never delivered gone, the
    other camera and the end of stream untouched."""
    import numpy as np

    from bench.faults import DETECTIONS, faulted_detections
    from bus.record import McapLog, read_log
    from motion.capture.pose import NO_PERSON
    from msgs import EndOfStream
    from tests.test_pose_nodes import _keypoints

    log = tmp_path / "clean.mcap"
    w = McapLog(str(log))
    for i in range(8):
        for side in ("left", "right"):
            w.write(DETECTIONS[side], _keypoints(side, i, i / 30, np.full((5, 2), 10.0 + i)), 1000 + i)
    for side in ("left", "right"):
        w.write(DETECTIONS[side], EndOfStream(seq=8, last_seq=7), 2000)
    w.close()

    def frames_of(path, side):
        return {int(m.msg.frame_index[0]): m.msg for m in read_log(str(path), {DETECTIONS[side]})
                if not isinstance(m.msg, EndOfStream)}

    dropped = faulted_detections(fault("frames dropped"), log, {3, 4}, tmp_path / "dropped.mcap")
    right, left = frames_of(dropped, "right"), frames_of(dropped, "left")
    assert sorted(right) == list(range(8)) and sorted(left) == list(range(8))
    for i in (3, 4):
        assert np.isnan(right[i].effectors_px).all() and (right[i].effectors_reason == NO_PERSON).all()
        assert (right[i].keypoints_conf == 0).all()
    assert np.isfinite(right[2].effectors_px).all() and np.isfinite(left[3].effectors_px).all()
    killed = faulted_detections(fault("detector killed"), log, {5, 6}, tmp_path / "killed.mcap")
    assert sorted(frames_of(killed, "right")) == [0, 1, 2, 3, 4, 7] and len(frames_of(killed, "left")) == 8
    ends = [m.topic for m in read_log(str(killed)) if isinstance(m.msg, EndOfStream)]
    assert sorted(ends) == sorted(DETECTIONS.values())
    both = faulted_detections(fault("person leaves"), log, {1}, tmp_path / "leaves.mcap")
    assert all(np.isnan(frames_of(both, s)[1].effectors_px).all() for s in ("left", "right"))
