"""tools.batch: a session of takes on dask.distributed (a LocalCluster, and a scheduler with two
workers started here on loopback), a broken take among good ones, a rerun that skips, a worker
killed under a take, and the bad inputs."""
from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("distributed", reason="the batch extra (dask[distributed]) is not installed")

from tests.conftest import free_base_port  # noqa: E402
from tools.batch import (OUTPUT_PARAM, LoopbackCluster, SessionError, check_settings, find_takes,  # noqa: E402
                         launch_argv)

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
OUTPUTS = ("joints.csv", "effectors.csv", "flags.csv", "contacts.csv", "markers.trc", "summary.json")


NOISE_M = 0.005     # per axis, on the take with a truth


def write_walk(path: Path, seed: int, seconds: float = 1.5, truth: bool = False) -> None:
    """A take: the project's generated walk as a positions CSV; with `truth`, the walk with noise
    and the clean walk beside it as NAME.truth.csv."""
    import numpy as np

    from motion.capture.synthetic import generated_walk
    from motion.formats.tables import format_positions_csv

    t, _, positions = generated_walk(seconds, 60.0, seed=seed)
    if truth:
        path.with_name(path.stem + ".truth.csv").write_text(format_positions_csv(t, positions))
        positions = positions + np.random.default_rng(seed).normal(0.0, NOISE_M, positions.shape)
    path.write_text(format_positions_csv(t, positions))


def make_session(folder: Path, seeds=(1, 2), broken: bool = True) -> Path:
    folder.mkdir(parents=True)
    for s in seeds:
        write_walk(folder / f"walk{s}.csv", s, truth=s == 1)
    if broken:
        (folder / "broken.csv").write_text("time,HeadX,HeadY\n0,1,2\n")   # not the paper's columns
    (folder / "notes.txt").write_text("not a take\n")
    return folder


def batch(*args, timeout=300, progress=False):
    return subprocess.run([sys.executable, "-m", "tools.batch", *map(str, args)] + ([] if progress else ["--no-progress"]),
                          cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=timeout)


def summary(out: Path) -> dict:
    with open(out / "summary.csv") as f:
        return {r["take"]: r for r in csv.DictReader(f)}


def outputs(take_dir: Path) -> dict:
    return {name: (take_dir / name).read_text() for name in OUTPUTS}


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    """A session of two walks and a broken take through the default LocalCluster."""
    base = tmp_path_factory.mktemp("batch")
    session, out = make_session(base / "session"), base / "out"
    r = batch(session, "--out", out)
    return session, out, r


def test_local_cluster_runs_the_session_and_the_broken_take_fails_alone(local_run):
    session, out, r = local_run
    assert r.returncode == 1, r.stdout + r.stderr        # one take failed
    rows = summary(out)
    assert set(rows) == {"walk1", "walk2", "broken"}      # notes.txt is no take
    assert "ignored (not takes): notes.txt" in r.stderr
    for name in ("walk1", "walk2"):
        row = rows[name]
        assert row["status"] == "ok" and row["run"] == "ran" and row["exit_code"] == "0", row
        assert int(row["frames_out"]) == 90 and row["log"] == f"{name}/log.txt"
        assert all((out / name / f).is_file() for f in OUTPUTS + ("log.txt", "take.json"))
        assert len((out / name / "joints.csv").read_text().splitlines()) == 91
    # walk1 has a truth: the pipeline takes it closer than its noise (3D RMS 8.7 mm)
    assert 0 < float(rows["walk1"]["effector_rmse_mm"]) < NOISE_M * 1000 * 3 ** 0.5
    assert rows["walk2"]["effector_rmse_mm"] == ""
    bad = rows["broken"]
    assert bad["status"] == "failed" and bad["exit_code"] == "1"
    assert "broken.csv:1: missing column(s)" in bad["error"] and bad["log"] == "broken/log.txt"
    assert "missing column(s)" in (out / "broken" / "log.txt").read_text()
    assert "broken failed: exit 1" in r.stderr and str(out / "broken" / "log.txt") in r.stderr
    html = (out / "index.html").read_text()
    assert 'href="walk1/log.txt"' in html and "3 take(s), 1 failed" in html and " mm</td>" in html
    assert not (out / ".partial").exists()                 # nothing half-written left


def test_rerun_skips_unchanged_takes_and_a_change_or_force_reruns(local_run):
    session, out, _ = local_run
    before = {n: (out / n / "joints.csv").stat().st_mtime_ns for n in ("walk1", "walk2")}
    r = batch(session, "--out", out)
    assert r.returncode == 1
    rows = summary(out)
    assert rows["walk1"]["run"] == rows["walk2"]["run"] == "skipped" and rows["walk1"]["status"] == "ok"
    assert rows["broken"]["run"] == "ran"                  # a failed take is tried again
    assert {n: (out / n / "joints.csv").stat().st_mtime_ns for n in before} == before
    # a changed input (walk2) and a changed setting (session.yaml, walk1) rerun their takes
    (session / "broken.csv").unlink()
    write_walk(session / "walk2.csv", 7)
    (session / "session.yaml").write_text("takes:\n  walk1:\n    set: [spline.max_gap_s=0.3]\n")
    r = batch(session, "--out", out)
    assert r.returncode == 0, r.stderr
    rows = summary(out)
    assert rows["walk1"]["run"] == rows["walk2"]["run"] == "ran" and set(rows) == {"walk1", "walk2"}
    assert "spline.max_gap_s=0.3" in json.loads((out / "walk1" / "take.json").read_text())["command"]
    # --force reruns an unchanged take
    (session / "walk2.csv").unlink()
    r = batch(session, "--out", out, "--force")
    assert r.returncode == 0 and summary(out)["walk1"]["run"] == "ran"


@pytest.fixture
def loopback_cluster(tmp_path):
    logs = tmp_path / "dask-logs"
    logs.mkdir()
    with LoopbackCluster(logs, workers=2, env=ENV) as c:
        yield c


def test_scheduler_with_two_workers_gives_the_local_clusters_outputs(local_run, loopback_cluster, tmp_path):
    _, local_out, _ = local_run
    session = make_session(tmp_path / "session", seeds=(1,), broken=True)
    out = tmp_path / "out"
    r = batch(session, "--out", out, "--scheduler", loopback_cluster.address, progress=True)
    assert r.returncode == 1, r.stdout + r.stderr + loopback_cluster.log_text()
    assert "2/2 takes, 1 failed" in r.stderr and "] 1/2 takes" in r.stderr      # the bar, a line a take
    rows = summary(out)
    assert rows["walk1"]["status"] == "ok" and rows["broken"]["status"] == "failed"
    assert outputs(out / "walk1") == outputs(local_out / "walk1")


def test_a_killed_worker_take_is_retried_elsewhere_once(local_run, loopback_cluster, tmp_path):
    _, local_out, _ = local_run
    session = make_session(tmp_path / "session", seeds=(1, 3, 4), broken=False)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "tools.batch", str(session), "--out", str(out), "--no-progress",
                             "--scheduler", loopback_cluster.address], cwd=ROOT, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 120
        while len(list((out / ".partial").glob("walk*"))) < 2:      # both workers under a take
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()[0]
            time.sleep(0.1)
        time.sleep(0.5)     # each worker has begun its first take (a take lasts seconds): w0 finishes none
        killed = loopback_cluster.workers["w0"]
        os.killpg(killed.pid, signal.SIGKILL)
        text, _ = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, text + loopback_cluster.log_text()
    rows = summary(out)
    assert sorted(rows) == ["walk1", "walk3", "walk4"] and all(r["status"] == "ok" for r in rows.values())
    records = [json.loads((out / n / "take.json").read_text()) for n in rows]
    assert all(rec["worker"] == "w1" for rec in records), records    # the killed worker finished none
    assert sorted(p.name for p in out.iterdir()) == ["index.html", "summary.csv", "walk1", "walk3", "walk4"]
    assert outputs(out / "walk1") == outputs(local_out / "walk1")
    for n in rows:   # exactly one take's files in each folder (no second attempt's, no half outputs)
        assert sorted(p.name for p in (out / n).iterdir()) == sorted(OUTPUTS + ("actor.yaml", "log.txt", "take.json"))


# ---- bad input ---------------------------------------------------------------------------
def test_a_session_with_nothing_a_take_can_be_made_of(tmp_path):
    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "notes.txt").write_text("x")
    (tmp_path / "s" / "stills").mkdir()
    (tmp_path / "s" / "stills" / "a.png").write_bytes(b"")
    r = batch(tmp_path / "s", "--out", tmp_path / "out")
    assert r.returncode == 2
    assert f"{tmp_path / 's'}: nothing a take can be made of" in r.stderr
    assert f"{tmp_path / 's' / 'stills'}: not a take" in r.stderr and "0 video(s)" in r.stderr
    assert not (tmp_path / "out").exists()


def test_videos_without_a_calibration(tmp_path):
    take = tmp_path / "s" / "lab"
    take.mkdir(parents=True)
    for name in ("cam01.mp4", "cam02.mp4", "Calib.qca.txt"):
        (take / name).write_bytes(b"")
    with pytest.raises(SessionError, match=r"lab: 2 video\(s\) \(cam01.mp4, cam02.mp4\) but no calibration "
                                           r"\(calib.yaml\); Calib.qca.txt is not in the conventions' format"):
        find_takes(tmp_path / "s")
    write_walk(tmp_path / "s" / "walk.csv", 1)        # among good takes it is an invalid take, alone
    takes, _ = find_takes(tmp_path / "s")
    assert [(t.name, t.kind) for t in takes] == [("lab", "invalid"), ("walk", "clip")]
    assert "no calibration" in takes[0].error


def test_a_scheduler_that_does_not_answer(tmp_path):
    session = make_session(tmp_path / "s", seeds=(1,), broken=False)
    address = f"tcp://127.0.0.1:{free_base_port(1)}"
    t0 = time.monotonic()
    r = batch(session, "--out", tmp_path / "out", "--scheduler", address, timeout=60)
    assert r.returncode == 2
    assert f"--scheduler {address}: the Dask scheduler does not answer" in r.stderr
    assert time.monotonic() - t0 < 30      # a few seconds to connect, plus the interpreter's start


def test_session_yaml_naming_a_take_that_does_not_exist(tmp_path):
    session = make_session(tmp_path / "s", seeds=(1,), broken=False)
    (session / "session.yaml").write_text("takes:\n  walk9: {set: [spline.max_gap_s=0.3]}\n")
    r = batch(session, "--out", tmp_path / "out")
    assert r.returncode == 2
    assert f"{session / 'session.yaml'}: takes: ['walk9'] is not a take of {session} (takes: walk1)" in r.stderr
    (session / "session.yaml").write_text("takes:\n  walk1: {set: [spline.no_such=1]}\n")
    takes, _ = find_takes(session)
    check_settings(takes)
    assert takes[0].kind == "invalid" and "no_such" in takes[0].error


def test_trc_clips_go_to_the_positions_graph(tmp_path):
    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "markers.trc").write_text("PathFileType\t4\t(X/Y/Z)\tmarkers.trc\n")
    takes, _ = find_takes(tmp_path / "s")
    assert takes[0].kind == "clip" and takes[0].graph == "graphs/positions.yaml"
    assert takes[0].sets == [f"source.path={(tmp_path / 's' / 'markers.trc').resolve()}"]


def test_a_video_take_of_a_four_camera_calibration_names_its_pair(tmp_path, shared_data):
    from tests.demo_data import demo_cameras, demo_video

    take = tmp_path / "s" / "lab"
    take.mkdir(parents=True)
    demo_cameras(shared_data).save(take / "calib.yaml")
    for cam in ("cam03", "cam01"):
        (take / f"{cam}.mp4").symlink_to(demo_video(shared_data, cam))
    takes, _ = find_takes(tmp_path / "s")
    t = takes[0]
    assert t.kind == "video" and t.graph == "graphs/video.yaml"
    assert t.sets[0].endswith("cam01.mp4") and t.sets[1].endswith("cam03.mp4")
    assert t.sets[3] == "triangulate.cameras=[cam01,cam03]"
    (take / "cam05.mp4").symlink_to(demo_video(shared_data, "cam02"))
    (tmp_path / "s" / "session.yaml").write_text("takes:\n  lab: {cameras: [cam05, cam03]}\n")
    with pytest.raises(SessionError, match="cam05 is none"):
        find_takes(tmp_path / "s")


def test_a_trc_take_from_a_real_clip_gives_what_launch_py_gives(tmp_path, mocap_clips):
    """A Pose2Sim-style TRC (HALPE markers, mm, Z up) of a shared mocap clip's points as a take: the
    batch routes it to graphs/positions.yaml and its outputs are launch.py's on the same file."""
    from motion.formats.bvh import clip_effector_tracks, parse_bvh
    from tests.test_keypoint_inputs import halpe_markers, pose2sim_trc

    clip = next(p for p in mocap_clips if p.name == "xia_neutral_walk_01.bvh")
    points = clip_effector_tracks(parse_bvh(clip.read_text(), clip.name)).keypoints()
    session = tmp_path / "s"
    session.mkdir()
    trc = session / "walk.trc"
    trc.write_text(pose2sim_trc(halpe_markers(points), points.times))
    out = tmp_path / "out"
    r = batch(session, "--out", out, "--workers", "1", timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert summary(out)["walk"]["status"] == "ok"
    takes, _ = find_takes(session)
    direct = tmp_path / "direct"
    argv = launch_argv(ROOT / "launch.py", ROOT / takes[0].graph, takes[0].sets + [f"{OUTPUT_PARAM[takes[0].graph]}={direct}"])
    d = subprocess.run(argv, cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=600)
    assert d.returncode == 0, d.stdout[-2000:] + d.stderr[-2000:]
    assert outputs(out / "walk") == outputs(direct)
    assert (out / "walk" / "actor.yaml").read_text() == (direct / "actor.yaml").read_text()
    assert len((out / "walk" / "joints.csv").read_text().splitlines()) > 100


def test_a_take_of_three_or_more_videos_uses_them_all(tmp_path, shared_data):
    """A take folder of the render's four videos: capture.videos of all of them (issue #26); session.yaml
    may pick three, or two (the pair, as before); a video named after no camera of the calibration is named."""
    clip = shared_data / "render" / "walk"
    take = tmp_path / "s" / "walk"
    take.mkdir(parents=True)
    (take / "calib.yaml").symlink_to(clip / "calib.yaml")
    for cam in ("cam3", "cam1", "cam4", "cam2"):
        (take / f"{cam}.mp4").symlink_to(clip / "videos" / f"{cam}.mp4")
    t = find_takes(tmp_path / "s")[0][0]
    assert t.kind == "video" and t.graph == "graphs/video.yaml"
    assert t.sets[0] == "capture.videos=[" + ",".join(str((take / f"cam{i}.mp4").resolve()) for i in range(1, 5)) + "]"
    assert len(t.inputs) == 5
    check_settings([t])
    assert t.kind == "video", t.error
    (tmp_path / "s" / "session.yaml").write_text("takes:\n  walk: {cameras: [cam4, cam2, cam1]}\n")
    t = find_takes(tmp_path / "s")[0][0]
    assert t.sets[0].startswith("capture.videos=[") and t.sets[0].count(".mp4") == 3 and "cam4.mp4," in t.sets[0]
    (tmp_path / "s" / "session.yaml").write_text("takes:\n  walk: {cameras: [cam4, cam2]}\n")
    t = find_takes(tmp_path / "s")[0][0]
    assert t.sets[0].endswith("cam4.mp4") and t.sets[1].endswith("cam2.mp4") and t.sets[3] == "triangulate.cameras=[cam4,cam2]"
    (tmp_path / "s" / "session.yaml").unlink()
    (take / "side.mp4").symlink_to(clip / "videos" / "cam1.mp4")
    with pytest.raises(SessionError, match="side is none"):
        find_takes(tmp_path / "s")


def test_takes_start_longest_first_by_their_work(tmp_path, shared_data):
    """take_cost (the order the takes are submitted in): four cameras of 120 frames before two cameras
    cut to 40 frames (capture.max_frames), the videos before any clip, a longer clip before a shorter;
    --takes-per-worker below 1 is a bad command line."""
    from tools.batch import take_cost

    clip = shared_data / "render" / "walk"
    session = tmp_path / "s"
    for name, cams in (("four", ("cam1", "cam2", "cam3", "cam4")), ("pair", ("cam1", "cam2"))):
        take = session / name
        take.mkdir(parents=True)
        (take / "calib.yaml").symlink_to(clip / "calib.yaml")
        for cam in cams:
            (take / f"{cam}.mp4").symlink_to(clip / "videos" / f"{cam}.mp4")
    write_walk(session / "long.csv", 1, seconds=3.0)
    write_walk(session / "short.csv", 2, seconds=1.5)
    (session / "session.yaml").write_text("takes:\n  pair: {set: [capture.max_frames=40]}\n")
    takes = find_takes(session)[0]
    order = [t.name for t in sorted(takes, key=lambda t: -take_cost(t))]
    assert order == ["four", "pair", "long", "short"], order
    r = batch(str(session), "--out", str(tmp_path / "out"), "--takes-per-worker", "0")
    assert r.returncode == 2 and "--takes-per-worker must be >= 1" in r.stderr
